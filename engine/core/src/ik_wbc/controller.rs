//! `IkWbcController`: the baseline controller, one QP per tick, with the input validation and the
//! hold-then-stop fault handling it shares with the MPC (`solver::FaultLadder`).
use super::qp::Qp;
use super::IkWbcSettings;
use crate::collision::Obstacles;
use crate::model::{KinematicsData, RobotModel};
use crate::ocp::residuals::{reference_matches, ResidualBlock};
use crate::ocp::{HorizonParams, OcpError, TaskSpec};
use crate::qp::QpStatus;
use crate::solver::{ControlMode, FaultLadder, RtiTimings, TickReport};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;
use std::time::Instant;

/// The baseline controller: same robot model, tasks and weights as the MPC, one QP per tick.
pub struct IkWbcController {
    pub(super) model: Arc<RobotModel>,
    pub(super) tasks: Vec<TaskSpec>,
    pub(super) task_names: Vec<String>,
    pub(super) state_names: Vec<String>,
    pub(super) settings: IkWbcSettings,
    pub(super) q_lo: Vec<f64>,
    pub(super) q_hi: Vec<f64>,
    pub(super) u_max: Vec<f64>,
    // workspace
    pub(super) kin: KinematicsData,
    pub(super) ee_jac: DMatrix<f64>,
    pub(super) collision_rows: crate::collision::CollisionRows,
    /// G = d xdot / d u (nx x nu)
    pub(super) g_mat: DMatrix<f64>,
    pub(super) unit_u: DVector<f64>,
    pub(super) zero_u: DVector<f64>,
    pub(super) xdot: DVector<f64>,
    pub(super) blocks: Vec<ResidualBlock>,
    /// per task: the residual's rate map J_i G (or J_u for a control task), dim x nu
    pub(super) rate_maps: Vec<DMatrix<f64>>,
    /// per task: the desired-rate offset (k e_i, capped; or e_i for a control task)
    pub(super) offsets: Vec<DVector<f64>>,
    pub(super) manip_grad: DVector<f64>,
    pub(super) lin_row: DVector<f64>,
    pub(super) qp: Qp,
    pub(super) task_costs: Vec<f64>,
    // outputs and fault handling
    pub(super) u: DVector<f64>,
    pub(super) x_ref: DVector<f64>,
    /// mode, failed ticks and the braking ramp of the safe stop
    pub(super) ladder: FaultLadder,
    pub(super) timings: RtiTimings,
    /// manipulability m(q) of the last tracked tick (for logs)
    pub(super) last_manipulability: f64,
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
        let nc = if settings.collision.shapes.is_empty() {
            0
        } else {
            settings.collision_rows
        };
        let qp = Qp::new(nu, nc, settings.qp_max_iter)?;
        let dims: Vec<usize> = tasks.iter().map(|t| t.kind.residual_dim(na, nb)).collect();
        Ok(IkWbcController {
            kin: KinematicsData::new(&model),
            ee_jac: DMatrix::zeros(6, nx),
            collision_rows: crate::collision::CollisionRows::new(nx, nc),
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
            ladder: FaultLadder::new(
                settings.max_hold_ticks,
                settings.stop_decel.clone(),
                settings.tick_s,
            ),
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
        self.ladder.mode()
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
        self.ladder.reset();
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

    /// One control tick at measured state `x` with this tick's parameters (knot 0 of W and the references).
    pub fn tick(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        obstacles: &Obstacles,
    ) -> TickReport {
        if self.ladder.is_stopping() {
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
        self.assemble(x, params, obstacles);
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
        self.ladder.track();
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
            mode: self.ladder.mode(),
            qp_status: status,
            timings: self.timings,
            fault,
            failed_ticks: self.ladder.failed_ticks(),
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
        self.timings = RtiTimings {
            qp_iterations: if status.is_some() {
                self.timings.qp_iterations
            } else {
                0
            },
            ..self.timings
        };
        if self.ladder.fail(true) {
            // Holding: brake the last command
            self.ladder.brake(&mut self.u);
        } else {
            self.ladder.stop(&mut self.u);
        }
        self.predict_if_valid(x);
        self.report(status, fault.map(|e| e.to_string()))
    }

    /// A tick of the latched safe stop: brake every control toward zero within the deceleration limits;
    /// predict from the measured state.
    fn decelerate(&mut self, x: &DVector<f64>) {
        self.ladder.stop(&mut self.u);
        self.predict_if_valid(x);
    }

    /// `predict` when the measured state has the right length and is finite.
    fn predict_if_valid(&mut self, x: &DVector<f64>) {
        if x.len() == self.x_ref.len() && x.iter().all(|v| v.is_finite()) {
            self.predict(x);
        }
    }
}
