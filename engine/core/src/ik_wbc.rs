//! The IK-based whole-body controller: the paper's baseline (IV.B), after Haviland et al. 2022, "A holistic
//! approach to reactive mobile manipulation". One QP per tick over the controls u (wheel speeds, joint
//! velocities) and one slack per collision circle; no horizon, so it is myopic by design.
//!
//! The QP, with xdot = G(x) u the whole-body model (diff-drive: (v cos th, v sin th, omega) from the
//! wheels) and, for every task i active at knot 0, its residual e_i and Jacobian J_i from `ocp::residuals`:
//!
//! ```text
//! minimise  sum_i w_i ||J_i G u + k e_i||^2_Qi  +  ||u||^2_R  +  c_m d/dt(w_m / m(q))  -  k_eps theta_eps omega
//!           +  sum_c (rho s_c^2 + sigma s_c)
//! s.t.      -u_max <= u <= u_max
//!           qdot_j >= -xi (q_j - q_lo_j - rho_s) / (rho_i - rho_s)     when q_j - q_lo_j < rho_i   (same at q_hi)
//!           d_c_dot + s_c >= -xi_c (d_c - r_c - d_s) / (d_i - d_s)       when d_c - r_c < d_i,  s_c >= 0
//! ```
//! with d/dt(w_m / m) = -(w_m / m^2) grad m^T qdot: Haviland's manipulability gradient ascent, weighted
//! so that it is the rate of the MPC's own manipulability cost w_m / m (paper eq. 9); k_eps theta_eps omega
//! is Haviland's term turning the base toward the arm. A task on the controls themselves (the wheel-velocity task) is tracked directly: w ||e(x, u)||^2_Q.
//! The weights W[i, 0], Q_i, R and the references are the MPC's, so both controllers share one cost.
use crate::model::{CollisionCircle, KinematicsData, RobotModel};
use crate::ocp::residuals::{evaluate, reference_matches, KnotKinematics, ResidualBlock};
use crate::ocp::{DistanceField, HorizonParams, OcpError, TaskKind, TaskSpec};
use crate::qp::clarabel::map_status;
use crate::qp::QpStatus;
use crate::solver::controller::brake;
use crate::solver::{ControlMode, RtiTimings, TickReport};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SupportedConeT};
use nalgebra::{DMatrix, DVector, Point2, Point3};
use std::sync::Arc;
use std::time::Instant;

/// Gains and limits of the baseline, fixed when it is built, with the default of each field (tuned on
/// the paper's reach experiment: docs/tuning.md).
#[derive(Clone, Debug)]
pub struct IkWbcSettings {
    /// control period, s; default 0.01 (100 Hz, as the MPC)
    pub tick_s: f64,
    /// k: task error to desired task rate, 1/s; default 1.0 (a 1/e time of 1 s, EE speed ~0.5 m/s at 0.5 m)
    pub task_gain: f64,
    /// cap on the norm of each task's desired rate k e_i (residual units per s); default 0.8.
    /// Far from the target the rate saturates instead of asking for metres per second, as in Haviland's
    /// servoing, so that the least-squares compromise under the velocity bounds keeps its direction.
    pub task_rate_max: f64,
    /// c_m: scale of the manipulability term c_m d/dt(w_m / m), w_m the plan's manipulability weight at
    /// knot 0 (the MPC's weight on 1/m, 0 = off); default 1.0: the baseline descends the MPC's own
    /// manipulability cost at its instantaneous rate
    pub manipulability_gain: f64,
    /// e_s: below this residual norm a state task's weight is multiplied by e_s / |e| (Haviland's slack
    /// cost 1/e), up to task_stiffening_max; default 0.05 (0 = off)
    pub task_stiffening_error_m: f64,
    /// cap of that factor; default 100
    pub task_stiffening_max: f64,
    /// k_eps: Haviland's base-orientation term -k_eps theta_eps omega, theta_eps the bearing of the EE
    /// in the base frame: turns a non-holonomic base to face its arm while an EE task is active, so the
    /// myopic QP does not stall with the target beside the base; default 0.5 (0 = off)
    pub base_heading_gain: f64,
    /// epsilon inside the root of m(q) (as the OCP's); default 1e-6
    pub manipulability_eps: f64,
    /// diagonal of R, one entry per control (the MPC's defaults: 1e-3 base controls, 1e-2 joints)
    pub control_cost: Vec<f64>,
    /// rho_i: a joint damper is active within this distance of its (margin-shrunk) limit, rad; default 0.5
    pub joint_influence_rad: f64,
    /// rho_s: the damper stops the joint this far inside its margin-shrunk limit, rad; default 0.02
    pub joint_stop_rad: f64,
    /// xi: joint damper gain, 1/s; default 1.0
    pub joint_damper_gain: f64,
    /// d_i: a collision damper is active when a circle's clearance is below this, m; default 0.3
    pub collision_influence_m: f64,
    /// d_s: clearance the collision damper keeps, m; default 0.03
    pub collision_stop_m: f64,
    /// xi_c: collision damper gain, 1/s; default 1.0
    pub collision_damper_gain: f64,
    /// rho (quadratic) and sigma (linear) cost of the collision slacks; defaults 1e4 and 1e2
    pub slack_quadratic: f64,
    pub slack_linear: f64,
    /// circles kept away from the distance field; default: the robot file's
    pub collision_circles: Vec<CollisionCircle>,
    /// failed QPs bridged by braking before a latched safe stop; default 10 (0.1 s at 100 Hz)
    pub max_hold_ticks: usize,
    /// deceleration limits while braking, per control; default 20 for base controls, 5 for joints
    pub stop_decel: Vec<f64>,
    /// interior-point iterations per QP; default 100
    pub qp_max_iter: u32,
}

impl IkWbcSettings {
    pub fn for_robot(model: &RobotModel) -> Self {
        let nb = model.base().n_controls();
        IkWbcSettings {
            tick_s: 0.01,
            task_gain: 1.0,
            task_rate_max: 0.8,
            manipulability_gain: 1.0,
            base_heading_gain: 0.5,
            task_stiffening_error_m: 0.05,
            task_stiffening_max: 100.0,
            manipulability_eps: 1e-6,
            control_cost: (0..model.nu())
                .map(|i| if i < nb { 1e-3 } else { 1e-2 })
                .collect(),
            joint_influence_rad: 0.5,
            joint_stop_rad: 0.02,
            joint_damper_gain: 1.0,
            collision_influence_m: 0.3,
            collision_stop_m: 0.03,
            collision_damper_gain: 1.0,
            slack_quadratic: 1e4,
            slack_linear: 1e2,
            collision_circles: model.collision_circles().to_vec(),
            max_hold_ticks: 10,
            stop_decel: (0..model.nu())
                .map(|i| if i < nb { 20.0 } else { 5.0 })
                .collect(),
            qp_max_iter: 100,
        }
    }

    fn validate(&self, nu: usize) -> Result<(), OcpError> {
        let bad = |what: String| Err(OcpError::Settings(format!("ik-wbc: {what}")));
        let positive = [
            ("tick_s", self.tick_s),
            ("task_rate_max", self.task_rate_max),
            ("joint_damper_gain", self.joint_damper_gain),
            ("collision_damper_gain", self.collision_damper_gain),
        ];
        for (name, v) in positive {
            // task_rate_max may be +inf (no cap)
            if v.is_nan() || v <= 0.0 || (name != "task_rate_max" && !v.is_finite()) {
                return bad(format!("{name} = {v} must be > 0"));
            }
        }
        let non_negative = [
            ("task_gain", self.task_gain),
            ("manipulability_gain", self.manipulability_gain),
            ("base_heading_gain", self.base_heading_gain),
            ("task_stiffening_error_m", self.task_stiffening_error_m),
            ("manipulability_eps", self.manipulability_eps),
            ("joint_stop_rad", self.joint_stop_rad),
            ("collision_stop_m", self.collision_stop_m),
            ("slack_quadratic", self.slack_quadratic),
            ("slack_linear", self.slack_linear),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} = {v} must be finite and >= 0"));
            }
        }
        if !(self.joint_influence_rad.is_finite() && self.joint_influence_rad > self.joint_stop_rad)
        {
            return bad(format!(
                "joint_influence_rad = {} must be finite and > joint_stop_rad = {}",
                self.joint_influence_rad, self.joint_stop_rad
            ));
        }
        if !(self.collision_influence_m.is_finite()
            && self.collision_influence_m > self.collision_stop_m)
        {
            return bad(format!(
                "collision_influence_m = {} must be finite and > collision_stop_m = {}",
                self.collision_influence_m, self.collision_stop_m
            ));
        }
        if !(self.task_stiffening_max.is_finite() && self.task_stiffening_max >= 1.0) {
            return bad(format!(
                "task_stiffening_max = {} must be finite and >= 1",
                self.task_stiffening_max
            ));
        }
        if self.slack_quadratic <= 0.0 && !self.collision_circles.is_empty() {
            return bad("slack_quadratic must be > 0 when there are collision circles".into());
        }
        if self.control_cost.len() != nu
            || self
                .control_cost
                .iter()
                .any(|r| !(r.is_finite() && *r > 0.0))
        {
            // R > 0 keeps the QP strictly convex when no task is active
            return bad(format!("control_cost needs {nu} finite entries > 0"));
        }
        if self.stop_decel.len() != nu
            || self.stop_decel.iter().any(|r| !(r.is_finite() && *r > 0.0))
        {
            return bad(format!("stop_decel needs {nu} finite entries > 0"));
        }
        if self.qp_max_iter == 0 {
            return bad("qp_max_iter must be at least 1".into());
        }
        Ok(())
    }
}

/// Haviland's error-adaptive task stiffness (his slack cost 1/e): max(1, e_s / |e|), capped. Near the
/// target a state task grows stiffer, so the linear manipulability and heading terms cannot hold the EE
/// at a steady offset; far away it is 1 and the weights are the MPC's.
pub fn task_stiffening(error_norm: f64, s: &IkWbcSettings) -> f64 {
    if s.task_stiffening_error_m <= 0.0 {
        return 1.0;
    }
    (s.task_stiffening_error_m / error_norm.max(1e-12)).clamp(1.0, s.task_stiffening_max)
}

/// The QP in Clarabel's standard form, built once; every tick refills the values in place.
/// Variables z = [u (nu), s (nc)]; rows (all in the nonnegative cone): u <= ub (nu), -u <= -lb (nu),
/// collision dampers (nc, dense in u), -s <= 0 (nc). Inactive damper rows keep their pattern with
/// zero coefficients and b = 1.
struct Qp {
    nu: usize,
    nc: usize,
    /// dense Hessian and gradient of 1/2 z^T H z + g^T z
    h: DMatrix<f64>,
    g: DVector<f64>,
    /// g as Clarabel takes it
    q_buf: Vec<f64>,
    /// dense constraint matrix and right-hand side
    a: DMatrix<f64>,
    b: Vec<f64>,
    p_csc: CscMatrix<f64>,
    /// (row, col) of each nonzero of P and A in CSC order
    p_idx: Vec<(usize, usize)>,
    a_csc: CscMatrix<f64>,
    a_idx: Vec<(usize, usize)>,
    solver: DefaultSolver<f64>,
}

fn csc_pattern(
    m: usize,
    n: usize,
    mut entries: Vec<(usize, usize)>,
) -> (CscMatrix<f64>, Vec<(usize, usize)>) {
    entries.sort_by_key(|&(r, c)| (c, r));
    let mut colptr = vec![0usize; n + 1];
    for &(_, c) in &entries {
        colptr[c + 1] += 1;
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    let rowval = entries.iter().map(|e| e.0).collect();
    let nnz = entries.len();
    (
        CscMatrix::new(m, n, colptr, rowval, vec![0.0; nnz]),
        entries,
    )
}

impl Qp {
    fn new(nu: usize, nc: usize, max_iter: u32) -> Result<Qp, OcpError> {
        let n = nu + nc;
        let m = 2 * nu + 2 * nc;
        let mut pe = Vec::new();
        for j in 0..nu {
            for i in 0..=j {
                pe.push((i, j));
            }
        }
        for c in 0..nc {
            pe.push((nu + c, nu + c));
        }
        let mut ae = Vec::new();
        for i in 0..nu {
            ae.push((i, i));
            ae.push((nu + i, i));
        }
        for c in 0..nc {
            let r = 2 * nu + c;
            for j in 0..nu {
                ae.push((r, j));
            }
            ae.push((r, nu + c));
            ae.push((2 * nu + nc + c, nu + c));
        }
        let (mut p_csc, p_idx) = csc_pattern(n, n, pe);
        let (mut a_csc, a_idx) = csc_pattern(m, n, ae);
        // a valid placeholder problem: P = I, A = the bound rows, b = 1
        for (v, &(r, c)) in p_csc.nzval.iter_mut().zip(&p_idx) {
            *v = if r == c { 1.0 } else { 0.0 };
        }
        let mut a = DMatrix::zeros(m, n);
        for i in 0..nu {
            a[(i, i)] = 1.0;
            a[(nu + i, i)] = -1.0;
        }
        for c in 0..nc {
            a[(2 * nu + c, nu + c)] = -1.0;
            a[(2 * nu + nc + c, nu + c)] = -1.0;
        }
        for (v, &(r, c)) in a_csc.nzval.iter_mut().zip(&a_idx) {
            *v = a[(r, c)];
        }
        let b = vec![1.0; m];
        // equilibration off: Clarabel keeps the scaling of the first data when updating in place, and
        // rows that are inactive (all zero) at build time would get a meaningless scale; presolve off so
        // updates are allowed; verbose off (defaults to on)
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .equilibrate_enable(false)
            .max_iter(max_iter)
            .build()
            .map_err(|e| OcpError::Settings(format!("ik-wbc: qp settings: {e}")))?;
        let cones = [SupportedConeT::NonnegativeConeT(m)];
        let solver = DefaultSolver::new(&p_csc, &vec![0.0; n], &a_csc, &b, &cones, settings)
            .map_err(|e| OcpError::Settings(format!("ik-wbc: cannot build the qp: {e:?}")))?;
        Ok(Qp {
            nu,
            nc,
            h: DMatrix::zeros(n, n),
            g: DVector::zeros(n),
            q_buf: vec![0.0; n],
            a,
            b,
            p_csc,
            p_idx,
            a_csc,
            a_idx,
            solver,
        })
    }

    /// Copy the dense data into the solver and solve; returns the status and the iterations.
    fn solve(&mut self) -> (QpStatus, usize) {
        for (v, &(r, c)) in self.p_csc.nzval.iter_mut().zip(&self.p_idx) {
            *v = 0.5 * (self.h[(r, c)] + self.h[(c, r)]);
        }
        for (v, &(r, c)) in self.a_csc.nzval.iter_mut().zip(&self.a_idx) {
            *v = self.a[(r, c)];
        }
        let finite = self.p_csc.nzval.iter().all(|v| v.is_finite())
            && self.a_csc.nzval.iter().all(|v| v.is_finite())
            && self.g.iter().all(|v| v.is_finite())
            && self.b.iter().all(|v| v.is_finite());
        if !finite {
            return (QpStatus::NumericalError, 0);
        }
        self.q_buf.copy_from_slice(self.g.as_slice());
        let ok = self.solver.update_P(&self.p_csc.nzval).is_ok()
            && self.solver.update_q(&self.q_buf).is_ok()
            && self.solver.update_A(&self.a_csc.nzval).is_ok()
            && self.solver.update_b(&self.b).is_ok();
        if !ok {
            return (QpStatus::NumericalError, 0);
        }
        self.solver.solve();
        let s = &self.solver.solution;
        let mut status = map_status(s.status);
        if status.is_usable() && !s.x.iter().all(|v| v.is_finite()) {
            status = QpStatus::NumericalError;
        }
        (status, s.iterations as usize)
    }

    fn solution(&self) -> &[f64] {
        &self.solver.solution.x
    }
}

/// The baseline controller: same robot model, tasks and weights as the MPC, one QP per tick.
pub struct IkWbcController {
    model: Arc<RobotModel>,
    tasks: Vec<TaskSpec>,
    task_names: Vec<String>,
    state_names: Vec<String>,
    settings: IkWbcSettings,
    q_lo: Vec<f64>,
    q_hi: Vec<f64>,
    u_max: Vec<f64>,
    // workspace
    kin: KinematicsData,
    ee_jac: DMatrix<f64>,
    point_jac: DMatrix<f64>,
    /// G = d xdot / d u (nx x nu)
    g_mat: DMatrix<f64>,
    unit_u: DVector<f64>,
    zero_u: DVector<f64>,
    xdot: DVector<f64>,
    blocks: Vec<ResidualBlock>,
    /// per task: the residual's rate map J_i G (or J_u for a control task), dim x nu
    rate_maps: Vec<DMatrix<f64>>,
    /// per task: the desired-rate offset (k e_i, capped; or e_i for a control task)
    offsets: Vec<DVector<f64>>,
    manip_grad: DVector<f64>,
    lin_row: DVector<f64>,
    qp: Qp,
    task_costs: Vec<f64>,
    // outputs and fault state
    u: DVector<f64>,
    x_ref: DVector<f64>,
    mode: ControlMode,
    failed_ticks: usize,
    timings: RtiTimings,
    /// manipulability m(q) of the last tracked tick (for logs)
    last_manipulability: f64,
}

impl IkWbcController {
    /// Build the baseline for `model` and `tasks`. Refuses bad settings and tasks (Q size and sign),
    /// naming the task or setting.
    pub fn new(
        model: Arc<RobotModel>,
        tasks: Vec<TaskSpec>,
        settings: IkWbcSettings,
    ) -> Result<IkWbcController, OcpError> {
        let (nx, nu, na, nb) = (
            model.nx(),
            model.nu(),
            model.n_arm(),
            model.base().n_controls(),
        );
        settings.validate(nu)?;
        crate::ocp::problem::validate_tasks(&tasks, na, nb)?;
        let crate::ocp::problem::RobotBounds { q_lo, q_hi, u_max } =
            crate::ocp::problem::RobotBounds::of(&model);
        let nc = settings.collision_circles.len();
        let qp = Qp::new(nu, nc, settings.qp_max_iter)?;
        let dims: Vec<usize> = tasks.iter().map(|t| t.kind.residual_dim(na, nb)).collect();
        Ok(IkWbcController {
            kin: KinematicsData::new(&model),
            ee_jac: DMatrix::zeros(6, nx),
            point_jac: DMatrix::zeros(6, nx),
            g_mat: DMatrix::zeros(nx, nu),
            unit_u: DVector::zeros(nu),
            zero_u: DVector::zeros(nu),
            xdot: DVector::zeros(nx),
            blocks: dims
                .iter()
                .map(|&d| ResidualBlock::new(d, nx, nu))
                .collect(),
            rate_maps: dims.iter().map(|&d| DMatrix::zeros(d, nu)).collect(),
            offsets: dims.iter().map(|&d| DVector::zeros(d)).collect(),
            manip_grad: DVector::zeros(na),
            lin_row: DVector::zeros(nu),
            qp,
            task_costs: vec![0.0; tasks.len()],
            u: DVector::zeros(nu),
            x_ref: DVector::zeros(nx),
            mode: ControlMode::Tracking,
            failed_ticks: 0,
            timings: RtiTimings::default(),
            last_manipulability: f64::NAN,
            task_names: tasks.iter().map(|t| t.name.clone()).collect(),
            state_names: model.state_names(),
            tasks,
            settings,
            q_lo,
            q_hi,
            u_max,
            model,
        })
    }

    pub fn model(&self) -> &Arc<RobotModel> {
        &self.model
    }
    pub fn settings(&self) -> &IkWbcSettings {
        &self.settings
    }
    pub fn task_names(&self) -> &[String] {
        &self.task_names
    }
    pub fn mode(&self) -> ControlMode {
        self.mode
    }
    /// w_i e_i^T Q_i e_i per task at the last tick (knot 0)
    pub fn task_costs(&self) -> &[f64] {
        &self.task_costs
    }
    /// |u_i| <= u_max[i]
    pub fn u_max(&self) -> &[f64] {
        &self.u_max
    }
    /// joint position bounds with the robot's margin (the dampers keep joint_stop_rad inside them)
    pub fn q_bounds(&self) -> (&[f64], &[f64]) {
        (&self.q_lo, &self.q_hi)
    }
    pub fn last_manipulability(&self) -> f64 {
        self.last_manipulability
    }
    /// The command of the last tick: control u and the state predicted one tick ahead, x + tick_s f(x, u).
    pub fn command(&self) -> (&DVector<f64>, &DVector<f64>) {
        (&self.u, &self.x_ref)
    }

    /// Start over at `x0` (clears a latched stop).
    pub fn reset(&mut self, x0: &DVector<f64>) {
        self.u.fill(0.0);
        self.x_ref.copy_from(x0);
        self.failed_ticks = 0;
        self.mode = ControlMode::Tracking;
    }

    /// Check the measured state: right length, finite, joints within their limits (+0.05 rad, as the MPC).
    pub fn validate_state(&self, x: &DVector<f64>) -> Result<(), OcpError> {
        if x.len() != self.model.nx() {
            return Err(OcpError::BadState {
                index: x.len(),
                name: "length".into(),
                value: x.len() as f64,
                why: format!("expected {} entries", self.model.nx()),
            });
        }
        if let Some((i, &v)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(OcpError::BadState {
                index: i,
                name: self.state_names[i].clone(),
                value: v,
                why: "not finite".into(),
            });
        }
        let tol = 0.05;
        for (j, joint) in self.model.arm_joints().iter().enumerate() {
            let q = x[3 + j];
            if q < joint.lower - tol || q > joint.upper + tol {
                return Err(OcpError::BadState {
                    index: 3 + j,
                    name: self.state_names[3 + j].clone(),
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

    /// Check this tick's parameters: shape, every weight of W and the manipulability weights finite and
    /// >= 0 (naming task and knot), the knot-0 references of the right kind and finite.
    pub fn validate_params(&self, params: &HorizonParams) -> Result<(), OcpError> {
        if params.n_knots() == 0
            || params.weights.n_tasks() != self.tasks.len()
            || params.refs.len() != self.tasks.len()
            || params.manipulability_weight.len() != params.n_knots()
        {
            return Err(OcpError::ParamsShape {
                got: params.n_knots(),
                want: params.n_knots().max(1),
                tasks: params.weights.n_tasks(),
                want_tasks: self.tasks.len(),
            });
        }
        crate::ocp::problem::validate_weights(params, &self.task_names)?;
        let (na, nb) = (self.model.n_arm(), self.model.base().n_controls());
        for (i, t) in self.tasks.iter().enumerate() {
            match params.refs[i].first() {
                Some(r) if reference_matches(&t.kind, r, na, nb) => {}
                _ => {
                    return Err(OcpError::BadReference {
                        task: t.name.clone(),
                        knot: 0,
                    })
                }
            }
        }
        Ok(())
    }

    /// Fill G = d f / d u at `x` (f is linear in u: column j is f(x, e_j)).
    fn fill_control_map(&mut self, x: &[f64]) {
        for j in 0..self.unit_u.len() {
            self.unit_u.fill(0.0);
            self.unit_u[j] = 1.0;
            self.model.f(x, self.unit_u.as_slice(), &mut self.xdot);
            self.g_mat.set_column(j, &self.xdot);
        }
    }

    /// Assemble the QP for state `x` (already validated) and this tick's parameters.
    fn assemble(&mut self, x: &DVector<f64>, params: &HorizonParams, field: &dyn DistanceField) {
        let xs = x.as_slice();
        let (nu, nc) = (self.qp.nu, self.qp.nc);
        let nb = self.model.base().n_controls();
        self.qp.h.fill(0.0);
        self.qp.g.fill(0.0);
        self.fill_control_map(xs);
        let s = &self.settings;
        let world_from_ee = self.model.ee_jacobian(xs, &mut self.kin, &mut self.ee_jac);
        let mut ee_active = false;
        // tasks: w ||M u + o||^2_Q with M = J G, o = k e (state tasks) or M = J_u, o = e(x, 0) (control tasks)
        for (i, task) in self.tasks.iter().enumerate() {
            self.task_costs[i] = 0.0;
            let w = params.weights.get(crate::ocp::TaskId(i), 0);
            if w == 0.0 {
                continue;
            }
            ee_active |= matches!(task.kind, TaskKind::EePose { .. } | TaskKind::EePosition);
            let kin = KnotKinematics {
                x: xs,
                u: Some(self.zero_u.as_slice()),
                world_from_ee: &world_from_ee,
                ee_jacobian: &self.ee_jac,
                n_base_u: nb,
            };
            let block = &mut self.blocks[i];
            evaluate(&task.kind, &params.refs[i][0], &kin, block);
            let (map, off) = (&mut self.rate_maps[i], &mut self.offsets[i]);
            let mut stiffening = 1.0;
            if matches!(task.kind, TaskKind::WheelVelocity) {
                map.copy_from(&block.ju);
                off.copy_from(&block.e);
            } else {
                block.jx.mul_to(&self.g_mat, map);
                off.copy_from(&block.e);
                stiffening = task_stiffening(off.norm(), s);
                let norm = off.norm() * s.task_gain;
                let scale = if norm > s.task_rate_max {
                    s.task_rate_max / norm
                } else {
                    1.0
                };
                *off *= s.task_gain * scale;
            }
            for (c, &qc) in task.q_diag.iter().enumerate() {
                if w * qc == 0.0 {
                    continue;
                }
                let e = block.e[c];
                self.task_costs[i] += w * qc * e * e;
                let sc = w * qc * stiffening;
                self.lin_row.copy_from(&map.row(c).transpose());
                let o = off[c];
                let mut huu = self.qp.h.view_mut((0, 0), (nu, nu));
                huu.ger(2.0 * sc, &self.lin_row, &self.lin_row, 1.0);
                let mut gu = self.qp.g.rows_mut(0, nu);
                gu.axpy(2.0 * sc * o, &self.lin_row, 1.0);
            }
        }
        for i in 0..nu {
            self.qp.h[(i, i)] += 2.0 * s.control_cost[i];
        }
        // Haviland's base orientation term: reward turning toward the EE (bearing in the base frame)
        if ee_active && s.base_heading_gain > 0.0 {
            let base_from_ee =
                self.kin.base_from_link[self.model.ee_frame().0] * self.model.link_from_ee();
            let p = base_from_ee.translation.vector;
            let bearing = p.y.atan2(p.x);
            for j in 0..nu {
                self.qp.g[j] -= s.base_heading_gain * bearing * self.g_mat[(2, j)];
            }
        }
        // manipulability: ascend m along its gradient (Haviland's -J_m^T qdot)
        let wm = params.manipulability_weight[0] * s.manipulability_gain;
        let m = self.model.manipulability_gradient(
            &xs[3..],
            s.manipulability_eps,
            &mut self.kin,
            &mut self.manip_grad,
        );
        self.last_manipulability = m;
        if wm > 0.0 && m > 0.0 {
            let scale = wm / (m * m);
            for j in 0..self.manip_grad.len() {
                self.qp.g[nb + j] -= scale * self.manip_grad[j];
            }
        }
        // bounds with joint-limit velocity dampers
        let (rho_i, rho_s, xi) = (s.joint_influence_rad, s.joint_stop_rad, s.joint_damper_gain);
        for i in 0..nu {
            let (mut lb, mut ub) = (-self.u_max[i], self.u_max[i]);
            if i >= nb {
                let j = i - nb;
                let q = xs[3 + j];
                let to_lo = q - self.q_lo[j];
                if to_lo < rho_i {
                    lb = lb.max(-xi * (to_lo - rho_s) / (rho_i - rho_s));
                }
                let to_hi = self.q_hi[j] - q;
                if to_hi < rho_i {
                    ub = ub.min(xi * (to_hi - rho_s) / (rho_i - rho_s));
                }
                // past the stop distance the damper pushes back; keep an interior for the solver
                let half = 0.5 * self.u_max[i];
                lb = lb.min(half);
                ub = ub.max(-half);
                if lb > ub {
                    let mid = 0.5 * (lb + ub);
                    lb = mid - 1e-6;
                    ub = mid + 1e-6;
                }
            }
            self.qp.b[i] = ub;
            self.qp.b[nu + i] = -lb;
        }
        // collision circles: d_dot + s >= -xi_c (clearance - d_s) / (d_i - d_s)
        // (ee_jacobian and manipulability_gradient left the forward kinematics of q in self.kin)
        let (d_i, d_s, xi_c) = (
            s.collision_influence_m,
            s.collision_stop_m,
            s.collision_damper_gain,
        );
        for (c, circle) in s.collision_circles.iter().enumerate() {
            let row = 2 * nu + c;
            for j in 0..nu {
                self.qp.a[(row, j)] = 0.0;
            }
            self.qp.b[row] = 1.0;
            self.qp.b[2 * nu + nc + c] = 0.0;
            self.qp.h[(nu + c, nu + c)] = 2.0 * s.slack_quadratic;
            self.qp.g[nu + c] = s.slack_linear;
            let base_p = self.kin.base_from_link[circle.link.0] * Point3::from(circle.offset);
            let world_p = crate::model::world_from_base(xs[0], xs[1], xs[2]) * base_p;
            let (d, grad) = field.distance_and_gradient(&Point2::new(world_p.x, world_p.y));
            let clearance = d - circle.radius;
            if !clearance.is_finite() || clearance >= d_i {
                continue;
            }
            self.model.point_jacobian_with_fk(
                xs,
                circle.link,
                &base_p.coords,
                &self.kin,
                &mut self.point_jac,
            );
            // d_dot = grad^T J_xy G u
            for j in 0..nu {
                let mut v = 0.0;
                for k in 0..self.g_mat.nrows() {
                    v += (grad.x * self.point_jac[(0, k)] + grad.y * self.point_jac[(1, k)])
                        * self.g_mat[(k, j)];
                }
                self.qp.a[(row, j)] = -v;
            }
            let lo = -xi_c * (clearance - d_s) / (d_i - d_s);
            self.qp.b[row] = -lo;
        }
    }

    /// The assembled objective 1/2 z^T H z + g^T z at z = (u, 0) and its gradient in u (for tests).
    pub fn qp_objective(&self, u: &DVector<f64>) -> (f64, DVector<f64>) {
        let nu = self.qp.nu;
        let h = self.qp.h.view((0, 0), (nu, nu));
        let g = self.qp.g.rows(0, nu);
        let hu = h * u;
        (0.5 * u.dot(&hu) + g.dot(u), hu + g)
    }

    /// Assemble the QP at `x` without solving (for tests and dumps).
    pub fn assemble_only(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        field: &dyn DistanceField,
    ) -> Result<(), OcpError> {
        self.validate_state(x)?;
        self.validate_params(params)?;
        self.assemble(x, params, field);
        Ok(())
    }

    /// One control tick at measured state `x` with this tick's parameters (knot 0 of W and the references).
    pub fn tick(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        field: &dyn DistanceField,
    ) -> TickReport {
        if matches!(self.mode, ControlMode::Stopping | ControlMode::Stopped) {
            self.decelerate(x);
            return self.report(None, None);
        }
        if let Err(e) = self
            .validate_state(x)
            .and_then(|()| self.validate_params(params))
        {
            return self.fail(x, None, Some(e));
        }
        let start = Instant::now();
        self.assemble(x, params, field);
        self.timings.prepare_s = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let (status, iterations) = self.qp.solve();
        self.timings.qp_s = start.elapsed().as_secs_f64();
        self.timings.qp_iterations = iterations;
        if !status.is_usable() {
            return self.fail(x, Some(status), None);
        }
        let z = self.qp.solution();
        for ((u, &zi), &max) in self.u.iter_mut().zip(z).zip(&self.u_max) {
            *u = zi.clamp(-max, max);
        }
        self.predict(x);
        self.failed_ticks = 0;
        self.mode = ControlMode::Tracking;
        self.report(Some(status), None)
    }

    /// x_ref = x + tick_s f(x, u)
    fn predict(&mut self, x: &DVector<f64>) {
        self.model
            .f(x.as_slice(), self.u.as_slice(), &mut self.xdot);
        self.x_ref.copy_from(x);
        self.x_ref.axpy(self.settings.tick_s, &self.xdot, 1.0);
    }

    fn report(&self, status: Option<QpStatus>, fault: Option<String>) -> TickReport {
        TickReport {
            mode: self.mode,
            qp_status: status,
            timings: self.timings,
            fault,
            failed_ticks: self.failed_ticks,
        }
    }

    /// A failed tick: brake (Holding) for up to `max_hold_ticks`, retrying the QP each tick, then a
    /// latched safe stop. There is no plan to follow: braking the last command is the baseline's bridge.
    fn fail(
        &mut self,
        x: &DVector<f64>,
        status: Option<QpStatus>,
        fault: Option<OcpError>,
    ) -> TickReport {
        self.failed_ticks += 1;
        self.timings = RtiTimings {
            qp_iterations: if status.is_some() {
                self.timings.qp_iterations
            } else {
                0
            },
            ..self.timings
        };
        self.decelerate(x);
        self.mode = if self.failed_ticks <= self.settings.max_hold_ticks {
            ControlMode::Holding
        } else if self.u.iter().any(|v| *v != 0.0) {
            ControlMode::Stopping
        } else {
            ControlMode::Stopped
        };
        self.report(status, fault.map(|e| e.to_string()))
    }

    /// Bring every control toward zero within the deceleration limits; predict from the measured state.
    fn decelerate(&mut self, x: &DVector<f64>) {
        let moving = brake(&mut self.u, &self.settings.stop_decel, self.settings.tick_s);
        if x.len() == self.x_ref.len() && x.iter().all(|v| v.is_finite()) {
            self.predict(x);
        }
        if matches!(self.mode, ControlMode::Stopping | ControlMode::Stopped) {
            self.mode = if moving {
                ControlMode::Stopping
            } else {
                ControlMode::Stopped
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Rk4Workspace;
    use crate::ocp::{EmptyField, OrientationError, ShapeField, TaskId, TaskReference};
    use crate::world::Shape2;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::path::Path;

    fn panda() -> Arc<RobotModel> {
        Arc::new(
            RobotModel::resolve(
                "panda-diffdrive",
                &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots"),
            )
            .unwrap(),
        )
    }

    fn task(name: &str, kind: TaskKind, q: f64, m: &RobotModel) -> TaskSpec {
        let dim = kind.residual_dim(m.n_arm(), m.base().n_controls());
        TaskSpec {
            name: name.into(),
            kind,
            q_diag: vec![q; dim],
        }
    }

    fn params_for(c: &IkWbcController, n_knots: usize) -> HorizonParams {
        let m = c.model().clone();
        let ready = DVector::from_column_slice(m.ready_pose());
        HorizonParams::new(&c.tasks, n_knots, |t| {
            crate::ocp::tasks::placeholder_reference(
                &t.kind,
                m.n_arm(),
                m.base().n_controls(),
                &ready,
            )
        })
    }

    /// The residual of task `i` at state x with controls u (for the wheel task) as a plain vector.
    fn residual(
        c: &IkWbcController,
        i: usize,
        r: &TaskReference,
        x: &[f64],
        u: &[f64],
    ) -> DVector<f64> {
        let m = c.model();
        let mut data = KinematicsData::new(m);
        let mut jac = DMatrix::zeros(6, m.nx());
        let pose = m.ee_jacobian(x, &mut data, &mut jac);
        let kin = KnotKinematics {
            x,
            u: Some(u),
            world_from_ee: &pose,
            ee_jacobian: &jac,
            n_base_u: m.base().n_controls(),
        };
        let t = &c.tasks[i];
        let mut b = ResidualBlock::new(t.q_diag.len(), m.nx(), m.nu());
        evaluate(&t.kind, r, &kin, &mut b);
        b.e
    }

    /// The baseline's cost written from its definition, with every rate taken by finite differences
    /// along the motion x +- h f(x, u): sum_i w_i ||e_i_dot + k e_i||^2_Q + ||u||^2_R + c_m d/dt(w_m / m)
    /// - k_eps theta_eps omega.
    fn direct_cost(c: &IkWbcController, p: &HorizonParams, x: &[f64], u: &[f64]) -> f64 {
        let m = c.model();
        let s = c.settings();
        // central differences: truncation O(h^2) ~ 1e-8; a smaller h leaves roundoff that the outer
        // difference in u amplifies
        let h = 1e-4;
        let mut xdot = DVector::zeros(m.nx());
        m.f(x, u, &mut xdot);
        let xp: Vec<f64> = x.iter().zip(xdot.iter()).map(|(a, d)| a + h * d).collect();
        let xm: Vec<f64> = x.iter().zip(xdot.iter()).map(|(a, d)| a - h * d).collect();
        let zero = vec![0.0; m.nu()];
        let mut cost = 0.0;
        for (i, t) in c.tasks.iter().enumerate() {
            let w = p.weights.get(TaskId(i), 0);
            let r = &p.refs[i][0];
            let mut stiff = 1.0;
            let v = if matches!(t.kind, TaskKind::WheelVelocity) {
                residual(c, i, r, x, u)
            } else {
                let e = residual(c, i, r, x, &zero);
                stiff = task_stiffening(e.norm(), s);
                let rate =
                    (residual(c, i, r, &xp, &zero) - residual(c, i, r, &xm, &zero)) / (2.0 * h);
                rate + s.task_gain * e
            };
            for (k, q) in t.q_diag.iter().enumerate() {
                cost += w * stiff * q * v[k] * v[k];
            }
        }
        for (i, r) in s.control_cost.iter().enumerate() {
            cost += r * u[i] * u[i];
        }
        let mut data = KinematicsData::new(m);
        let inv_m_dot = (1.0 / m.manipulability(&xp[3..], s.manipulability_eps, &mut data)
            - 1.0 / m.manipulability(&xm[3..], s.manipulability_eps, &mut data))
            / (2.0 * h);
        cost += s.manipulability_gain * p.manipulability_weight[0] * inv_m_dot;
        let ee_on = c.tasks.iter().enumerate().any(|(i, t)| {
            p.weights.get(TaskId(i), 0) > 0.0
                && matches!(t.kind, TaskKind::EePose { .. } | TaskKind::EePosition)
        });
        if ee_on {
            // bearing of the EE in the base frame, and the turn rate theta_dot
            let mut data = KinematicsData::new(m);
            m.forward_kinematics(&x[3..], &mut data);
            let b = (data.base_from_link[m.ee_frame().0] * m.link_from_ee())
                .translation
                .vector;
            cost -= s.base_heading_gain * b.y.atan2(b.x) * xdot[2];
        }
        cost
    }

    #[test]
    fn qp_objective_gradient_matches_finite_differences_of_the_cost() {
        let m = panda();
        let (na, nb) = (m.n_arm(), m.base().n_controls());
        let tasks = vec![
            task(
                "ee",
                TaskKind::EePose {
                    orientation: OrientationError::Trace,
                },
                10.0,
                &m,
            ),
            task(
                "ee_rv",
                TaskKind::EePose {
                    orientation: OrientationError::RotationVector,
                },
                3.0,
                &m,
            ),
            task("base", TaskKind::BasePosition, 5.0, &m),
            task("heading", TaskKind::BaseHeading, 2.0, &m),
            task("wheels", TaskKind::WheelVelocity, 1.5, &m),
            task("posture", TaskKind::Posture, 0.5, &m),
        ];
        let mut s = IkWbcSettings::for_robot(&m);
        s.task_gain = 1.7;
        s.task_rate_max = f64::INFINITY; // the cap rescales the offset only; checked separately below
        let mut c = IkWbcController::new(m.clone(), tasks, s).unwrap();
        let mut p = params_for(&c, 21);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..20 {
            let mut x = vec![
                rng.gen_range(-2.0..2.0),
                rng.gen_range(-2.0..2.0),
                rng.gen_range(-3.0..3.0),
            ];
            x.extend(
                m.arm_joints()
                    .iter()
                    .map(|j| rng.gen_range(j.lower + 0.3..j.upper - 0.3)),
            );
            let x = DVector::from_vec(x);
            let target = Isometry3::from_parts(
                Translation3::new(
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(0.3..1.0),
                ),
                UnitQuaternion::from_euler_angles(
                    rng.gen_range(-3.0..3.0),
                    rng.gen_range(-1.5..1.5),
                    rng.gen_range(-3.0..3.0),
                ),
            );
            p.refs[0][0] = TaskReference::Pose(target);
            p.refs[1][0] = TaskReference::Pose(target);
            p.refs[2][0] = TaskReference::Position2(Vector2::new(0.4, -0.3));
            p.refs[3][0] = TaskReference::Heading(0.7);
            p.refs[4][0] = TaskReference::Velocity(DVector::from_element(nb, 0.3));
            p.refs[5][0] = TaskReference::Posture(DVector::from_element(na, -0.2));
            let weights: Vec<f64> = (0..6).map(|_| rng.gen_range(0.1..3.0)).collect();
            let u = DVector::from_fn(m.nu(), |_, _| rng.gen_range(-1.0..1.0));
            // each task alone (so a failure names it), then all together with the manipulability term
            for only in (0..6).map(Some).chain([None]) {
                for (i, w) in weights.iter().enumerate() {
                    let on = only.is_none_or(|o| o == i);
                    p.weights.set(TaskId(i), 0, if on { *w } else { 0.0 });
                }
                p.manipulability_weight[0] = if only.is_none() { 0.05 } else { 0.0 };
                c.assemble_only(&x, &p, &EmptyField).unwrap();
                let (_, grad) = c.qp_objective(&u);
                let h = 1e-3; // the cost is quadratic in u up to O(1e-8) terms
                for j in 0..m.nu() {
                    let (mut up, mut um) = (u.clone(), u.clone());
                    up[j] += h;
                    um[j] -= h;
                    let fd = (direct_cost(&c, &p, x.as_slice(), up.as_slice())
                        - direct_cost(&c, &p, x.as_slice(), um.as_slice()))
                        / (2.0 * h);
                    assert!(
                        (grad[j] - fd).abs() <= 1e-5 * (1.0 + fd.abs()),
                        "trial {trial}, task {only:?}: dJ/du{j} = {} vs fd {fd}",
                        grad[j]
                    );
                }
            }
        }
    }

    #[test]
    fn task_rate_cap_scales_the_desired_rate_to_its_maximum() {
        let m = panda();
        let tasks = vec![task("base", TaskKind::BasePosition, 1.0, &m)];
        let mut s = IkWbcSettings::for_robot(&m);
        s.task_gain = 2.0;
        s.task_rate_max = 0.5;
        let mut c = IkWbcController::new(m.clone(), tasks, s).unwrap();
        let mut p = params_for(&c, 1);
        p.weights.set(TaskId(0), 0, 1.0);
        p.refs[0][0] = TaskReference::Position2(Vector2::new(3.0, 4.0)); // e = (-3, -4), |k e| = 10
        c.assemble_only(&m.default_state(), &p, &EmptyField)
            .unwrap();
        assert!((c.offsets[0][0] + 0.3).abs() < 1e-12 && (c.offsets[0][1] + 0.4).abs() < 1e-12);
    }

    #[test]
    fn tasks_stiffen_near_their_target_up_to_the_cap() {
        let m = panda();
        let mut s = IkWbcSettings::for_robot(&m);
        assert_eq!(task_stiffening(1.0, &s), 1.0);
        assert!((task_stiffening(0.01, &s) - 5.0).abs() < 1e-12);
        assert_eq!(task_stiffening(0.0, &s), 100.0);
        s.task_stiffening_error_m = 0.0;
        assert_eq!(task_stiffening(1e-6, &s), 1.0);
    }

    fn simulate(
        c: &mut IkWbcController,
        p: &HorizonParams,
        field: &dyn DistanceField,
        x0: DVector<f64>,
        ticks: usize,
        mut each: impl FnMut(&DVector<f64>, &TickReport),
    ) -> DVector<f64> {
        let m = c.model().clone();
        let mut ws = Rk4Workspace::new(&m);
        let mut x = x0;
        for _ in 0..ticks {
            let r = c.tick(&x, p, field);
            each(&x, &r);
            let (u, _) = c.command();
            x = m.integrate(x.as_slice(), u.as_slice(), 0.01, 2, &mut ws);
        }
        x
    }

    #[test]
    fn joint_dampers_keep_every_joint_inside_its_limits() {
        let m = panda();
        let tasks = vec![task("posture", TaskKind::Posture, 10.0, &m)];
        let mut c = IkWbcController::new(m.clone(), tasks, IkWbcSettings::for_robot(&m)).unwrap();
        let (q_lo, q_hi) = (c.q_bounds().0.to_vec(), c.q_bounds().1.to_vec());
        let mut p = params_for(&c, 21);
        p.weights.fill_row(TaskId(0), 50.0);
        // even joints pulled 1 rad past the upper limit, odd ones past the lower
        let target: Vec<f64> = m
            .arm_joints()
            .iter()
            .enumerate()
            .map(|(j, a)| {
                if j % 2 == 0 {
                    a.upper + 1.0
                } else {
                    a.lower - 1.0
                }
            })
            .collect();
        p.refs[0][0] = TaskReference::Posture(DVector::from_vec(target));
        let mut worst: f64 = f64::INFINITY;
        let x = simulate(&mut c, &p, &EmptyField, m.default_state(), 800, |x, r| {
            assert_eq!(r.mode, ControlMode::Tracking, "{:?}", r);
            for j in 0..q_lo.len() {
                worst = worst.min(x[3 + j] - q_lo[j]).min(q_hi[j] - x[3 + j]);
            }
        });
        assert!(
            worst >= 0.0,
            "a joint went {} rad past its margin-shrunk limit",
            -worst
        );
        // and the dampers let each joint come close to its stop distance (0.02 rad inside)
        for j in 0..q_lo.len() {
            let gap = if j % 2 == 0 {
                q_hi[j] - x[3 + j]
            } else {
                x[3 + j] - q_lo[j]
            };
            assert!(gap < 0.1, "joint {j} stopped {gap} rad from its limit");
        }
    }

    #[test]
    fn collision_dampers_keep_the_base_off_a_wall() {
        let m = panda();
        let tasks = vec![task("base", TaskKind::BasePosition, 10.0, &m)];
        let mut c = IkWbcController::new(m.clone(), tasks, IkWbcSettings::for_robot(&m)).unwrap();
        let mut p = params_for(&c, 21);
        p.weights.fill_row(TaskId(0), 10.0);
        p.refs[0][0] = TaskReference::Position2(Vector2::new(4.0, 0.0)); // behind the wall
        let wall = ShapeField::new(vec![Shape2::Box {
            center: Point2::new(2.0, 0.0),
            half_extents: Vector2::new(0.1, 2.0),
            yaw: 0.0,
        }]);
        let mut kin = KinematicsData::new(&m);
        let mut min_clear = f64::INFINITY;
        simulate(&mut c, &p, &wall, m.default_state(), 1500, |x, r| {
            assert_eq!(r.mode, ControlMode::Tracking);
            m.forward_kinematics(&x.as_slice()[3..], &mut kin);
            for (i, circle) in m.collision_circles().iter().enumerate() {
                let w = m.collision_circle_center(x.as_slice(), i, &kin);
                let (d, _) = wall.distance_and_gradient(&Point2::new(w.x, w.y));
                min_clear = min_clear.min(d - circle.radius);
            }
        });
        assert!(min_clear >= 0.0, "collision: clearance {min_clear} m");
        assert!(
            min_clear < 0.06,
            "the base never came near the wall ({min_clear} m)"
        );
    }

    #[test]
    fn bad_weights_are_refused_naming_task_and_knot() {
        let m = panda();
        let tasks = vec![
            task("ee", TaskKind::EePosition, 10.0, &m),
            task("base", TaskKind::BasePosition, 1.0, &m),
        ];
        let mut c = IkWbcController::new(m.clone(), tasks, IkWbcSettings::for_robot(&m)).unwrap();
        let mut p = params_for(&c, 21);
        p.weights.set(TaskId(1), 3, f64::NAN);
        let r = c.tick(&m.default_state(), &p, &EmptyField);
        assert_eq!(r.mode, ControlMode::Holding);
        assert_eq!(
            r.fault.as_deref(),
            Some("weight of task 'base' at knot 3 is NaN: weights must be finite and >= 0")
        );
        assert!(c.command().0.iter().all(|v| *v == 0.0));
        p.weights.set(TaskId(1), 3, 1.0);
        p.weights.set(TaskId(0), 0, -2.0);
        let r = c.tick(&m.default_state(), &p, &EmptyField);
        assert_eq!(
            r.fault.as_deref(),
            Some("weight of task 'ee' at knot 0 is -2: weights must be finite and >= 0")
        );
        p.weights.set(TaskId(0), 0, 1.0);
        p.manipulability_weight[5] = f64::INFINITY;
        let r = c.tick(&m.default_state(), &p, &EmptyField);
        assert_eq!(
            r.fault.as_deref(),
            Some("manipulability weight at knot 5 is inf: weights must be finite and >= 0")
        );
        p.manipulability_weight[5] = 0.0;
        let r = c.tick(&m.default_state(), &p, &EmptyField);
        assert_eq!((r.mode, r.fault), (ControlMode::Tracking, None));
        // a bad Q is refused when the controller is built
        let mut bad = task("ee", TaskKind::EePosition, 10.0, &m);
        bad.q_diag[1] = -1.0;
        let e = IkWbcController::new(m.clone(), vec![bad], IkWbcSettings::for_robot(&m))
            .err()
            .unwrap();
        assert_eq!(
            e.to_string(),
            "task 'ee': Q entry 1 is -1: Q must be finite and >= 0 (positive semi-definite)"
        );
        let mut s = IkWbcSettings::for_robot(&m);
        s.joint_stop_rad = 0.6;
        let e = IkWbcController::new(m.clone(), vec![], s).err().unwrap();
        assert!(e.to_string().contains("joint_influence_rad"), "{e}");
    }

    #[test]
    fn failed_qps_brake_then_latch_a_safe_stop() {
        let m = panda();
        let tasks = vec![task("base", TaskKind::BasePosition, 10.0, &m)];
        let mut c =
            IkWbcController::new(m.clone(), tasks.clone(), IkWbcSettings::for_robot(&m)).unwrap();
        let mut p = params_for(&c, 1);
        p.weights.set(TaskId(0), 0, 10.0);
        p.refs[0][0] = TaskReference::Position2(Vector2::new(3.0, 0.0));
        let x = m.default_state();
        assert_eq!(c.tick(&x, &p, &EmptyField).mode, ControlMode::Tracking);
        let u_good = c.command().0.clone();
        assert!(u_good[0] > 1.0, "drives forward: {u_good}");
        // one interior-point iteration cannot solve the QP: every tick now fails
        let mut s = IkWbcSettings::for_robot(&m);
        s.qp_max_iter = 1;
        let mut f = IkWbcController::new(m.clone(), tasks, s).unwrap();
        f.u.copy_from(&u_good);
        let mut modes = Vec::new();
        for i in 0..200 {
            let r = f.tick(&x, &p, &EmptyField);
            // the QP is retried while braking (and reported), then the stop is latched: no more QPs
            assert_eq!(
                r.qp_status,
                (i <= 10).then_some(QpStatus::MaxIterations),
                "tick {i}"
            );
            modes.push(r.mode);
        }
        assert!(
            modes[..10].iter().all(|m| *m == ControlMode::Holding),
            "{modes:?}"
        );
        assert_eq!(*modes.last().unwrap(), ControlMode::Stopped);
        assert!(f.command().0.iter().all(|v| *v == 0.0));
        f.reset(&x);
        assert_eq!(f.mode(), ControlMode::Tracking);
    }
}
