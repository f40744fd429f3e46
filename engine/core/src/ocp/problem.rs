//! The whole-body OCP (paper eq. 1, 5-11) and its Gauss-Newton linearisation into an `OcpQp`:
//! multiple shooting over the RK4 model, x_0 fixed, a weighted sum of task residuals plus the
//! manipulability term 1/m(q) plus ||u||^2_R at every knot, box bounds on joints and controls, and
//! collision constraints (signed distance >= margin, robot shapes against obstacles and each other). Everything per tick is preallocated here.
use super::horizon::HorizonParams;
use super::residuals::{evaluate, reference_matches, KnotKinematics, ResidualBlock};
use super::tasks::{TaskId, TaskSpec};
use crate::collision::{CollisionRows, Obstacles, RobotGeometry};
use crate::model::{KinematicsData, Rk4Workspace, RobotModel};
use crate::qp::{OcpDims, OcpQp, QpSparsity};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// Settings of the OCP, fixed when the controller is built. Defaults are the paper's / reference scenario's.
#[derive(Clone, Debug)]
pub struct OcpSettings {
    /// horizon length N (knots 0..=N); default 20
    pub n: usize,
    /// shooting interval, s; default 0.1
    pub dt: f64,
    /// Levenberg-Marquardt term added to the Gauss-Newton Hessian, and the floor of its adaptation;
    /// default 2e-2 (why: docs/tuning.md)
    pub lm_damping: f64,
    /// ceiling of the adaptive Levenberg-Marquardt term (`Ocp::adapt_lm_damping`); default 1; equal to
    /// `lm_damping`: fixed damping (why: docs/tuning.md)
    pub lm_damping_max: f64,
    /// epsilon inside the root of m(q) = sqrt(det(Jt Jt^T) + eps); default 1e-6
    pub manipulability_eps: f64,
    /// diagonal of R (one entry per control); default 1e-3 for base controls, 1e-2 for joints
    pub control_cost: Vec<f64>,
    /// the robot's collision shapes, self pairs and margin; default: the robot file's
    pub collision: RobotGeometry,
    /// collision rows per knot at most (the closest pairs); default 8
    pub collision_rows_per_knot: usize,
    /// pairs farther apart than this get no row, m; default 0.3
    pub collision_activation_m: f64,
    /// cost of violating a collision row, per metre (an L1 penalty, `OcpQp::g_penalty`), in the
    /// re-solve of a QP that is primal infeasible with hard rows (`RtiSolver::feedback`): a
    /// linearisation point that no step within the bounds can bring out of every margin at once (a
    /// plan that went through a pair without a row, a push into contact) still gives a step, which
    /// leaves the contact as fast as the penalty buys. Feasible QPs keep hard rows (soft at 1e4, the
    /// door run violated rows on purpose in 280 ticks: their multipliers exceed 1e4 while the leaf
    /// presses on the base); a larger penalty needs more interior-point iterations (a far reach's
    /// first QP: 21 at 1e2, 39 at 1e3, over 50 at 1e4). 0: no re-solve; default 1e3
    pub collision_penalty: f64,
    /// diagonal of R_d in ||u_0 - u_prev||^2_Rd, the change of control from the last applied command
    /// (one entry per control); default 1e-2 for base controls, 1e-3 for joints (why: docs/tuning.md)
    pub control_rate_cost: Vec<f64>,
}

impl OcpSettings {
    pub fn for_robot(model: &RobotModel) -> Self {
        let nb = model.base().n_controls();
        OcpSettings {
            n: 20,
            dt: 0.1,
            lm_damping: 2e-2,
            lm_damping_max: 1.0,
            manipulability_eps: 1e-6,
            control_cost: (0..model.nu())
                .map(|i| if i < nb { 1e-3 } else { 1e-2 })
                .collect(),
            collision: model.collision().clone(),
            collision_rows_per_knot: 8,
            collision_activation_m: 0.3,
            collision_penalty: 1e3,
            control_rate_cost: (0..model.nu())
                .map(|i| if i < nb { 1e-2 } else { 1e-3 })
                .collect(),
        }
    }
}

/// Bad problem data, naming the task, knot or state entry concerned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OcpError {
    #[error(transparent)]
    Weight(#[from] super::weights::BadWeight),
    #[error("task '{task}': Q entry {index} is {value}: Q must be finite and >= 0 (positive semi-definite)")]
    BadQ {
        task: String,
        index: usize,
        value: f64,
    },
    #[error("task '{task}': Q has {got} entries but its residual has {want}")]
    QSize {
        task: String,
        got: usize,
        want: usize,
    },
    #[error(
        "task '{task}' at knot {knot}: the reference is missing, of the wrong kind, or not finite"
    )]
    BadReference { task: String, knot: usize },
    #[error("manipulability weight at knot {knot} is {value}: weights must be finite and >= 0")]
    BadManipulabilityWeight { knot: usize, value: f64 },
    #[error("horizon parameters have {got} knots / {tasks} tasks but the OCP has {want} knots / {want_tasks} tasks")]
    ParamsShape {
        got: usize,
        want: usize,
        tasks: usize,
        want_tasks: usize,
    },
    #[error("measured state entry {index} ({name}) is {value}: {why}")]
    BadState {
        index: usize,
        name: String,
        value: f64,
        why: String,
    },
    #[error("invalid OCP settings: {0}")]
    Settings(String),
}

/// A state/control trajectory over the horizon (the linearisation point, or a solution).
#[derive(Clone, Debug)]
pub struct Trajectory {
    pub x: Vec<DVector<f64>>,
    pub u: Vec<DVector<f64>>,
}

impl Trajectory {
    /// x_k = x0 for all k, u = 0.
    pub fn constant(x0: &DVector<f64>, n: usize, nu: usize) -> Self {
        Trajectory {
            x: vec![x0.clone(); n + 1],
            u: vec![DVector::zeros(nu); n],
        }
    }
    /// Advance the trajectory by a fraction `a` in (0, 1] of one interval: x_k <- (1-a) x_k + a x_{k+1}
    /// (a = 1 drops the first interval). The last knot and the last control are kept.
    pub fn shift_by(&mut self, a: f64) {
        let a = a.clamp(0.0, 1.0);
        let n = self.u.len();
        for k in 0..n {
            let (head, tail) = self.x.split_at_mut(k + 1);
            head[k].zip_apply(&tail[0], |xk, xk1| *xk = (1.0 - a) * *xk + a * xk1);
        }
        for k in 0..n.saturating_sub(1) {
            let (head, tail) = self.u.split_at_mut(k + 1);
            head[k].zip_apply(&tail[0], |uk, uk1| *uk = (1.0 - a) * *uk + a * uk1);
        }
    }
}

/// Refuse tasks whose Q has the wrong size or an entry that is not finite and >= 0 (Q must be PSD:
/// Clarabel returns "Solved" at a maximiser for an indefinite cost).
pub fn validate_tasks(tasks: &[TaskSpec], n_arm: usize, n_base_u: usize) -> Result<(), OcpError> {
    for t in tasks {
        let want = t.kind.residual_dim(n_arm, n_base_u);
        if t.q_diag.len() != want {
            return Err(OcpError::QSize {
                task: t.name.clone(),
                got: t.q_diag.len(),
                want,
            });
        }
        if let Some((index, &value)) = t
            .q_diag
            .iter()
            .enumerate()
            .find(|(_, q)| !(q.is_finite() && **q >= 0.0))
        {
            return Err(OcpError::BadQ {
                task: t.name.clone(),
                index,
                value,
            });
        }
    }
    Ok(())
}

/// Refuse NaN, infinite or negative weights in W and in the manipulability weights, naming task and knot.
pub fn validate_weights(params: &HorizonParams, task_names: &[String]) -> Result<(), OcpError> {
    params.weights.validate(task_names)?;
    if let Some((knot, &value)) = params
        .manipulability_weight
        .iter()
        .enumerate()
        .find(|(_, w)| !(w.is_finite() && **w >= 0.0))
    {
        return Err(OcpError::BadManipulabilityWeight { knot, value });
    }
    Ok(())
}

/// The robot's limits as the controllers use them: joint positions with the robot file's margin, and
/// |u_i| <= u_max[i] (base control limits, then URDF joint velocities times the velocity scale).
pub struct RobotBounds {
    pub q_lo: Vec<f64>,
    pub q_hi: Vec<f64>,
    pub u_max: Vec<f64>,
}

impl RobotBounds {
    pub fn of(model: &RobotModel) -> Self {
        let margin = model.position_margin();
        let joints = model.arm_joints();
        let mut u_max = model.base_control_max().to_vec();
        u_max.extend(joints.iter().map(|j| j.velocity * model.velocity_scale()));
        RobotBounds {
            q_lo: joints.iter().map(|j| j.lower + margin).collect(),
            q_hi: joints.iter().map(|j| j.upper - margin).collect(),
            u_max,
        }
    }
}

/// The OCP for one robot and task set, with every buffer the linearisation needs.
pub struct Ocp {
    model: Arc<RobotModel>,
    tasks: Vec<TaskSpec>,
    task_names: Vec<String>,
    settings: OcpSettings,
    dims: OcpDims,
    q_lo: Vec<f64>,
    q_hi: Vec<f64>,
    u_max: Vec<f64>,
    // workspace
    kin: KinematicsData,
    ee_jac: DMatrix<f64>,
    collision_rows: CollisionRows,
    rk4: Rk4Workspace,
    blocks: Vec<ResidualBlock>,
    manip_grad: DVector<f64>,
    x_next: DVector<f64>,
    /// sum over knots of w e^T Q e per task at the last linearisation (for logs)
    task_costs: Vec<f64>,
    /// min over knots >= 1 and collision rows of the signed distance at the last linearisation, m
    min_clearance: f64,
    /// the control applied in the last tick, for the control-rate cost (None: first tick)
    u_prev: Option<DVector<f64>>,
    /// the Levenberg-Marquardt term of the next linearisation (adapted within the settings' range)
    lm_damping: f64,
    /// the nonlinear cost of the trajectory at the last linearisation
    linearized_cost: f64,
    /// estimated velocity offset of the arm joints (measured minus commanded), rad/s: the dynamics
    /// become q_dot = u + offset (zero: the nominal model)
    arm_velocity_offset: DVector<f64>,
}

impl Ocp {
    pub fn new(
        model: Arc<RobotModel>,
        tasks: Vec<TaskSpec>,
        settings: OcpSettings,
    ) -> Result<Ocp, OcpError> {
        let (nx, nu, na, nb) = (
            model.nx(),
            model.nu(),
            model.n_arm(),
            model.base().n_controls(),
        );
        if settings.n == 0 || !(settings.dt.is_finite() && settings.dt > 0.0) {
            return Err(OcpError::Settings(format!(
                "horizon n = {} and dt = {} must be > 0",
                settings.n, settings.dt
            )));
        }
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if !(non_negative(settings.lm_damping) && non_negative(settings.manipulability_eps)) {
            return Err(OcpError::Settings(
                "lm_damping and manipulability_eps must be finite and >= 0".into(),
            ));
        }
        if !(settings.lm_damping_max.is_finite() && settings.lm_damping_max >= settings.lm_damping)
        {
            return Err(OcpError::Settings(format!(
                "lm_damping_max = {} must be finite and >= lm_damping = {}",
                settings.lm_damping_max, settings.lm_damping
            )));
        }
        if settings.lm_damping_max > settings.lm_damping && settings.lm_damping == 0.0 {
            return Err(OcpError::Settings(format!(
                "adaptive damping (lm_damping_max = {} > lm_damping) needs lm_damping > 0: it scales from there",
                settings.lm_damping_max
            )));
        }
        if settings.control_rate_cost.len() != nu
            || settings
                .control_rate_cost
                .iter()
                .any(|r| !(r.is_finite() && *r >= 0.0))
        {
            return Err(OcpError::Settings(format!(
                "control_rate_cost needs {nu} finite entries >= 0"
            )));
        }
        if settings.control_cost.len() != nu
            || settings
                .control_cost
                .iter()
                .any(|r| !(r.is_finite() && *r >= 0.0))
        {
            return Err(OcpError::Settings(format!(
                "control_cost needs {nu} finite entries >= 0"
            )));
        }
        validate_tasks(&tasks, na, nb)?;
        let RobotBounds { q_lo, q_hi, u_max } = RobotBounds::of(&model);
        if !(settings.collision_activation_m.is_finite() && settings.collision_activation_m >= 0.0)
        {
            return Err(OcpError::Settings(format!(
                "collision_activation_m = {} must be finite and >= 0",
                settings.collision_activation_m
            )));
        }
        if !(settings.collision_penalty.is_finite() && settings.collision_penalty >= 0.0) {
            return Err(OcpError::Settings(format!(
                "collision_penalty = {} must be finite and >= 0",
                settings.collision_penalty
            )));
        }
        let has_pairs = !settings.collision.shapes.is_empty();
        let nc = if has_pairs {
            settings.collision_rows_per_knot
        } else {
            0
        };
        let mut ng = vec![nc; settings.n + 1];
        ng[0] = 0;
        let dims = OcpDims {
            n: settings.n,
            nx,
            nu,
            ng,
        };
        let blocks = tasks
            .iter()
            .map(|t| ResidualBlock::new(t.kind.residual_dim(na, nb), nx, nu))
            .collect();
        Ok(Ocp {
            kin: KinematicsData::new(&model),
            ee_jac: DMatrix::zeros(6, nx),
            collision_rows: CollisionRows::new(nx, nc),
            rk4: Rk4Workspace::new(&model),
            blocks,
            manip_grad: DVector::zeros(na),
            x_next: DVector::zeros(nx),
            task_costs: vec![0.0; tasks.len()],
            min_clearance: f64::INFINITY,
            u_prev: None,
            lm_damping: settings.lm_damping,
            linearized_cost: 0.0,
            arm_velocity_offset: DVector::zeros(na),
            task_names: tasks.iter().map(|t| t.name.clone()).collect(),
            model,
            tasks,
            settings,
            dims,
            q_lo,
            q_hi,
            u_max,
        })
    }

    pub fn model(&self) -> &Arc<RobotModel> {
        &self.model
    }
    pub fn tasks(&self) -> &[TaskSpec] {
        &self.tasks
    }
    pub fn task_names(&self) -> &[String] {
        &self.task_names
    }
    pub fn task_id(&self, name: &str) -> Option<TaskId> {
        self.task_names.iter().position(|n| n == name).map(TaskId)
    }
    pub fn settings(&self) -> &OcpSettings {
        &self.settings
    }
    pub fn dims(&self) -> &OcpDims {
        &self.dims
    }
    /// per-control bound |u_i| <= u_max[i]
    pub fn u_max(&self) -> &[f64] {
        &self.u_max
    }
    /// joint position bounds with the robot's margin
    pub fn q_bounds(&self) -> (&[f64], &[f64]) {
        (&self.q_lo, &self.q_hi)
    }
    /// The structural zeros of this OCP's QPs: A_k = I + the theta column of the base rows (f depends on
    /// the state only through theta, and theta_dot not at all), B_k = the base rows for the base controls
    /// plus the arm's identity, S_k = 0 and D_k = 0 (no task or constraint mixes x and u), R_k diagonal
    /// (control costs and the wheel-velocity task are diagonal).
    pub fn qp_sparsity(&self) -> QpSparsity {
        let (nx, nu) = (self.dims.nx, self.dims.nu);
        let nb = self.model.base().n_controls();
        let mut a = nalgebra::DMatrix::from_element(nx, nx, false);
        for i in 0..nx {
            a[(i, i)] = true;
        }
        a[(0, 2)] = true;
        a[(1, 2)] = true;
        let mut b = nalgebra::DMatrix::from_element(nx, nu, false);
        for i in 0..3 {
            for j in 0..nb {
                b[(i, j)] = true;
            }
        }
        for i in 0..self.model.n_arm() {
            b[(3 + i, nb + i)] = true;
        }
        QpSparsity {
            a: Some(a),
            b: Some(b),
            s_zero: true,
            r_diagonal: true,
            d_zero: true,
        }
    }

    /// The control applied last tick (the control-rate cost pulls u_0 toward it); None forgets it.
    pub fn set_previous_control(&mut self, u: Option<&DVector<f64>>) {
        match (u, &mut self.u_prev) {
            (Some(u), Some(p)) => p.copy_from(u),
            (Some(u), None) => self.u_prev = Some(u.clone()),
            (None, p) => *p = None,
        }
    }
    pub fn task_costs(&self) -> &[f64] {
        &self.task_costs
    }
    pub fn min_clearance(&self) -> f64 {
        self.min_clearance
    }
    /// Fresh horizon parameters for this OCP (zero weights, placeholder references of the right kinds).
    pub fn new_params(&self) -> HorizonParams {
        let (na, nb) = (self.model.n_arm(), self.model.base().n_controls());
        let ready = DVector::from_column_slice(self.model.ready_pose());
        HorizonParams::new(&self.tasks, self.dims.n + 1, |t| {
            super::tasks::placeholder_reference(&t.kind, na, nb, &ready)
        })
    }

    /// Check the per-tick parameters: weights finite and >= 0, references of the right kind and finite.
    pub fn validate_params(&self, params: &HorizonParams) -> Result<(), OcpError> {
        let n_knots = self.dims.n + 1;
        if params.n_knots() != n_knots
            || params.weights.n_tasks() != self.tasks.len()
            || params.refs.len() != self.tasks.len()
        {
            return Err(OcpError::ParamsShape {
                got: params.n_knots(),
                want: n_knots,
                tasks: params.weights.n_tasks(),
                want_tasks: self.tasks.len(),
            });
        }
        validate_weights(params, &self.task_names)?;
        let (na, nb) = (self.model.n_arm(), self.model.base().n_controls());
        for (i, t) in self.tasks.iter().enumerate() {
            if params.refs[i].len() != n_knots {
                return Err(OcpError::BadReference {
                    task: t.name.clone(),
                    knot: params.refs[i].len(),
                });
            }
            for (k, r) in params.refs[i].iter().enumerate() {
                if !reference_matches(&t.kind, r, na, nb) {
                    return Err(OcpError::BadReference {
                        task: t.name.clone(),
                        knot: k,
                    });
                }
            }
        }
        Ok(())
    }

    /// Reject a measured state that is not finite or whose joints are far outside their limits.
    pub fn validate_state(&self, x: &DVector<f64>) -> Result<(), OcpError> {
        // names only on the error path: this runs every tick and must not allocate
        let names = || self.model.state_names();
        if x.len() != self.dims.nx {
            return Err(OcpError::BadState {
                index: x.len(),
                name: "length".into(),
                value: x.len() as f64,
                why: format!("expected {} entries", self.dims.nx),
            });
        }
        for (i, &v) in x.iter().enumerate() {
            if !v.is_finite() {
                return Err(OcpError::BadState {
                    index: i,
                    name: names()[i].clone(),
                    value: v,
                    why: "not finite".into(),
                });
            }
        }
        let tol = 0.05; // rad beyond the URDF limit: sensor noise or physics overshoot, not garbage
        for (j, joint) in self.model.arm_joints().iter().enumerate() {
            let q = x[3 + j];
            if q < joint.lower - tol || q > joint.upper + tol {
                return Err(OcpError::BadState {
                    index: 3 + j,
                    name: names()[3 + j].clone(),
                    value: q,
                    why: format!(
                        "outside the joint limits [{}, {}]",
                        joint.lower, joint.upper
                    ),
                });
            }
        }
        Ok(())
    }

    /// Linearise around `traj` and write the QP in the step (dx, du) into `qp` (all but qp.x0).
    /// `params` must have passed `validate_params`.
    pub fn linearize(
        &mut self,
        traj: &Trajectory,
        params: &HorizonParams,
        obstacles: &Obstacles,
        qp: &mut OcpQp,
    ) {
        let (n, nx, nu) = (self.dims.n, self.dims.nx, self.dims.nu);
        let na = self.model.n_arm();
        let lm2 = 2.0 * self.lm_damping;
        let mut cost = 0.0;
        self.task_costs.fill(0.0);
        self.min_clearance = f64::INFINITY;
        for k in 0..=n {
            let x = traj.x[k].as_slice();
            let qk = &mut qp.q_mat[k];
            qk.fill(0.0);
            qp.q_vec[k].fill(0.0);
            for i in 0..nx {
                qk[(i, i)] = lm2;
            }
            if k < n {
                qp.s_mat[k].fill(0.0);
                qp.r_mat[k].fill(0.0);
                qp.r_vec[k].fill(0.0);
                for i in 0..nu {
                    let r = self.settings.control_cost[i];
                    qp.r_mat[k][(i, i)] = lm2 + 2.0 * r;
                    qp.r_vec[k][i] = 2.0 * r * traj.u[k][i];
                }
                if k == 0 {
                    if let Some(u_prev) = &self.u_prev {
                        for i in 0..nu {
                            let rd = self.settings.control_rate_cost[i];
                            qp.r_mat[0][(i, i)] += 2.0 * rd;
                            qp.r_vec[0][i] += 2.0 * rd * (traj.u[0][i] - u_prev[i]);
                        }
                    }
                }
                cost += self.control_cost(k, &traj.u[k]);
            }
            // tasks
            self.evaluate_tasks(k, traj, params);
            for (i, task) in self.tasks.iter().enumerate() {
                let w = params.weights.get(TaskId(i), k);
                if w == 0.0 {
                    continue;
                }
                let block = &self.blocks[i];
                for (c, &qc) in task.q_diag.iter().enumerate() {
                    let s = w * qc;
                    if s == 0.0 {
                        continue;
                    }
                    let e = block.e[c];
                    self.task_costs[i] += s * e * e;
                    let jx = block.jx.row(c);
                    qp.q_mat[k].ger(2.0 * s, &jx.transpose(), &jx.transpose(), 1.0);
                    qp.q_vec[k].axpy(2.0 * s * e, &jx.transpose(), 1.0);
                    if k < n && matches!(task.kind, super::tasks::TaskKind::WheelVelocity) {
                        let ju = block.ju.row(c);
                        qp.r_mat[k].ger(2.0 * s, &ju.transpose(), &ju.transpose(), 1.0);
                        qp.r_vec[k].axpy(2.0 * s * e, &ju.transpose(), 1.0);
                    }
                }
            }
            // manipulability: residual rho = sqrt(w / m), cost w / m
            let wm = params.manipulability_weight[k];
            if wm > 0.0 {
                let m = self.manipulability_at(&x[3..]);
                if m > 0.0 {
                    cost += wm / m;
                    let rho = (wm / m).sqrt();
                    let scale = -0.5 * rho / m; // d rho / d q = -0.5 sqrt(w) m^-3/2 dm/dq
                    for a in 0..na {
                        for b in 0..na {
                            qp.q_mat[k][(3 + a, 3 + b)] +=
                                2.0 * scale * scale * self.manip_grad[a] * self.manip_grad[b];
                        }
                        qp.q_vec[k][3 + a] += 2.0 * rho * scale * self.manip_grad[a];
                    }
                }
            }
            // dynamics
            if k < n {
                let (a, b) = (&mut qp.a[k], &mut qp.b[k]);
                self.model.rk4(
                    x,
                    traj.u[k].as_slice(),
                    self.settings.dt,
                    &mut self.x_next,
                    Some((a, b)),
                    &mut self.rk4,
                );
                for j in 0..na {
                    self.x_next[3 + j] += self.arm_velocity_offset[j] * self.settings.dt;
                }
                qp.c[k].copy_from(&self.x_next);
                qp.c[k] -= &traj.x[k + 1];
                // bounds on u
                for i in 0..nu {
                    qp.u_lb[k][i] = -self.u_max[i] - traj.u[k][i];
                    qp.u_ub[k][i] = self.u_max[i] - traj.u[k][i];
                }
            }
            if k >= 1 {
                for j in 0..na {
                    qp.x_lb[k][3 + j] = self.q_lo[j] - x[3 + j];
                    qp.x_ub[k][3 + j] = self.q_hi[j] - x[3 + j];
                }
                // collision: d + grad^T dx >= margin for the closest pairs, hard (evaluate_tasks
                // left the forward kinematics of x_k in self.kin); unused rows are free
                let n_rows = self.collision_rows.max_rows();
                if n_rows > 0 {
                    let rows = self.collision_rows.evaluate(
                        &self.model,
                        &self.settings.collision,
                        x,
                        &self.kin,
                        obstacles,
                        self.settings.collision_activation_m,
                    );
                    let geometry = &self.settings.collision;
                    for r in 0..n_rows {
                        qp.d_mat[k].row_mut(r).fill(0.0);
                        qp.g_ub[k][r] = f64::INFINITY;
                        qp.g_penalty[k][r] = 0.0;
                        match rows.get(r) {
                            Some(row) => {
                                for c in 0..nx {
                                    qp.c_mat[k][(r, c)] = row.gradient[c];
                                }
                                qp.g_lb[k][r] = geometry.margin_for(row.pair) - row.distance;
                                self.min_clearance = self.min_clearance.min(row.distance);
                            }
                            None => {
                                qp.c_mat[k].row_mut(r).fill(0.0);
                                qp.g_lb[k][r] = f64::NEG_INFINITY;
                            }
                        }
                    }
                }
            }
        }
        self.linearized_cost = cost + self.task_costs.iter().sum::<f64>();
    }

    /// Residuals and Jacobians of every task weighted at knot k into `self.blocks` (the others are left
    /// as they were).
    fn evaluate_tasks(&mut self, k: usize, traj: &Trajectory, params: &HorizonParams) {
        let x = traj.x[k].as_slice();
        let u = traj.u.get(k).map(|u| u.as_slice());
        let world_from_ee = self.model.ee_jacobian(x, &mut self.kin, &mut self.ee_jac);
        let kin = KnotKinematics {
            x,
            u,
            world_from_ee: &world_from_ee,
            ee_jacobian: &self.ee_jac,
            n_base_u: self.model.base().n_controls(),
        };
        for (i, task) in self.tasks.iter().enumerate() {
            if params.weights.get(TaskId(i), k) != 0.0 {
                evaluate(&task.kind, &params.refs[i][k], &kin, &mut self.blocks[i]);
            }
        }
    }

    /// m(q) of the arm posture `q`, its gradient into `self.manip_grad` (allocation free, unlike
    /// `RobotModel::manipulability`, which builds a dynamic J J^T).
    fn manipulability_at(&mut self, q: &[f64]) -> f64 {
        self.model.manipulability_gradient(
            q,
            self.settings.manipulability_eps,
            &mut self.kin,
            &mut self.manip_grad,
        )
    }

    /// Control cost r u^2 at knot k, plus the control-rate cost at knot 0.
    fn control_cost(&self, k: usize, u: &DVector<f64>) -> f64 {
        let mut c: f64 = (0..u.len())
            .map(|i| self.settings.control_cost[i] * u[i] * u[i])
            .sum();
        if let (0, Some(u_prev)) = (k, &self.u_prev) {
            c += (0..u.len())
                .map(|i| self.settings.control_rate_cost[i] * (u[i] - u_prev[i]).powi(2))
                .sum::<f64>();
        }
        c
    }

    /// The nonlinear cost of `traj`: every task's w e^T Q e, the control and control-rate costs and the
    /// manipulability term, summed over the knots (what `linearize` models to second order).
    pub fn cost(&mut self, traj: &Trajectory, params: &HorizonParams) -> f64 {
        let n = self.dims.n;
        let mut cost = 0.0;
        for k in 0..=n {
            let x = traj.x[k].as_slice();
            if k < n {
                cost += self.control_cost(k, &traj.u[k]);
            }
            self.evaluate_tasks(k, traj, params);
            for (i, task) in self.tasks.iter().enumerate() {
                let w = params.weights.get(TaskId(i), k);
                let e = &self.blocks[i].e;
                if w != 0.0 {
                    cost += w * task
                        .q_diag
                        .iter()
                        .zip(e.iter())
                        .map(|(q, e)| q * e * e)
                        .sum::<f64>();
                }
            }
            let wm = params.manipulability_weight[k];
            if wm > 0.0 {
                let m = self.manipulability_at(&x[3..]);
                if m > 0.0 {
                    cost += wm / m;
                }
            }
        }
        cost
    }

    /// The nonlinear cost at the last linearisation point.
    pub fn linearized_cost(&self) -> f64 {
        self.linearized_cost
    }

    /// The Levenberg-Marquardt term the next linearisation adds.
    pub fn lm_damping(&self) -> f64 {
        self.lm_damping
    }

    /// Adapt the Levenberg-Marquardt term to how well the last QP's Gauss-Newton model predicted the
    /// cost of the step it took: `model_error` = |cost after the step - model's cost| / |model's change|.
    /// Above 3/4 the damping is raised x4, below 1/4 lowered x0.8, within [lm_damping, lm_damping_max].
    /// Rising fast and falling slowly keeps a limit cycle from restarting as soon as it stops. Returns
    /// the new value.
    pub fn adapt_lm_damping(&mut self, model_error: f64) -> f64 {
        let (lo, hi) = (self.settings.lm_damping, self.settings.lm_damping_max);
        if model_error > 0.75 || model_error.is_nan() {
            self.lm_damping = (4.0 * self.lm_damping).min(hi);
        } else if model_error < 0.25 {
            self.lm_damping = (0.8 * self.lm_damping).max(lo);
        }
        self.lm_damping
    }

    /// The arm joints' velocity offset the predictions add to the commanded joint velocities (a
    /// disturbance estimate, see `MpcController`); one entry per joint, rad/s.
    pub fn set_arm_velocity_offset(&mut self, offset: &[f64]) {
        self.arm_velocity_offset.copy_from_slice(offset);
    }
    pub fn arm_velocity_offset(&self) -> &DVector<f64> {
        &self.arm_velocity_offset
    }

    /// Back to the settings' damping (a fresh start).
    pub fn reset_lm_damping(&mut self) {
        self.lm_damping = self.settings.lm_damping;
    }
}
