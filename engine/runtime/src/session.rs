//! `Session`: the control loop of one robot as a value. Built once from a robot model, its world, a
//! behaviour and settings; then once per tick `prepare(t)` (before the measurement: sample the plan at
//! the predicted state, linearise) and `feedback(&measurement)` (stage bookkeeping on the measurement,
//! the QP at the measured state, the command and one `TickRecord`). It owns the plan runner, the
//! controller, the collision world with the stage's `allow_contact` applied, the knot spacing, the
//! disturbance estimate (inside the MPC), gripper events and plan swaps.
use crate::collision::CollisionWorld;
use crate::controller::Controller;
use crate::settings::{ControllerKind, SessionSettings, SettingsError};
use crate::source::{ParamSource, SourceEvent};
use crate::tick_record::{Diagnostic, Level, TickRecord};
use nalgebra::{DVector, Isometry3};
use std::sync::Arc;
use std::time::Instant;
use wbmpc_behaviour::{Observation, Plan, SwapMode};
use wbmpc_core::ik_wbc::{IkWbcController, IkWbcSettings};
use wbmpc_core::model::{KinematicsData, RobotModel};
use wbmpc_core::ocp::{HorizonParams, Ocp, OcpError, OcpSettings, TaskId, TaskReference};
use wbmpc_core::qp::OcpQp;
use wbmpc_core::solver::{ControlMode, ControllerSettings, MpcController, RtiSolver};
use wbmpc_core::world::World;
use wbmpc_core::{Command, GripperCommand, Measurement};

/// Why a session could not be built or could not take a tick.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// the behaviour's tasks or the robot do not make an OCP
    #[error("cannot build the controller: {0}")]
    Problem(#[from] OcpError),
    /// a measurement the session cannot use at all (a robot of another size)
    #[error("measurement at t = {t} s: {message}")]
    Measurement { t: f64, message: String },
    #[error("plan swap refused: {0}")]
    Swap(String),
}

/// What `feedback` produces: the command for the robot and the record of the tick.
#[derive(Debug)]
pub struct TickOutput<'a> {
    pub command: &'a Command,
    pub record: &'a TickRecord,
    /// the behaviour ended at this measurement, with its own verdict; the session keeps
    /// controlling the last stage (the robot holds its targets) if the host goes on
    pub finished: Option<bool>,
}

/// The session's counts of what happened so far (for a host's summary).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SessionCounts {
    pub ticks: usize,
    /// ticks whose QP failed or that did not run the controller's plan (holding, stopping)
    pub solver_failures: usize,
    /// ticks whose parameters changed after the measurement (a stage switch, a swap) and were
    /// prepared again inside `feedback`
    pub late_preparations: usize,
}

/// QP failure and fault messages a session keeps per run at most (one per failing tick otherwise).
const MAX_FAULT_MESSAGES: usize = 100;

/// One robot's control loop as a value: call `prepare(t)` before each measurement (the next tick's
/// time) and `feedback(&measurement)` when it arrives; see the module doc.
pub struct Session {
    model: Arc<RobotModel>,
    source: Box<dyn ParamSource>,
    controller: Box<dyn Controller>,
    collision: CollisionWorld,
    params: HorizonParams,
    task_names: Vec<String>,
    settings: SessionSettings,
    knot_dt_s: f64,
    start_state: DVector<f64>,
    kin: KinematicsData,
    /// the last measurement, and the state the controller predicts for the next one
    measured: Measurement,
    predicted: Measurement,
    has_measurement: bool,
    /// the time the parameters and the controller were prepared for
    prepared_at: Option<f64>,
    prepare_ms: f64,
    command: Command,
    record: TickRecord,
    plan_version: String,
    /// every plan version that ran and when it took over (s)
    plan_versions: Vec<(String, f64)>,
    stage: String,
    finished: Option<bool>,
    counts: SessionCounts,
    fault_messages: usize,
    /// diagnostics raised between ticks (plan swaps from code), reported with the next record
    pending: Vec<Diagnostic>,
}

impl Session {
    /// A session running the compiled `plan` on `model` in `world`.
    pub fn new(
        model: Arc<RobotModel>,
        world: &World,
        plan: Plan,
        settings: SessionSettings,
    ) -> Result<Session, SessionError> {
        Self::with_source(
            model,
            CollisionWorld::of_world(world),
            Box::new(crate::source::PlanSource::new(plan)),
            settings,
        )
        .map(|mut s| {
            s.set_start_from(world);
            s
        })
    }

    /// A session with any parameter source and collision world (the built-in reach, a benchmark's
    /// fixed obstacles). The robot starts at its ready posture at the origin (`set_start_state`).
    pub fn with_source(
        model: Arc<RobotModel>,
        collision: CollisionWorld,
        source: Box<dyn ParamSource>,
        settings: SessionSettings,
    ) -> Result<Session, SessionError> {
        Self::with_problem(model, collision, source, settings, None, None)
    }

    /// `with_source` with the OCP's and the MPC's own settings instead of the robot's defaults (the
    /// horizon and knot spacing of `settings` still apply).
    pub fn with_problem(
        model: Arc<RobotModel>,
        collision: CollisionWorld,
        source: Box<dyn ParamSource>,
        settings: SessionSettings,
        ocp_settings: Option<OcpSettings>,
        mpc_settings: Option<ControllerSettings>,
    ) -> Result<Session, SessionError> {
        settings.validate()?;
        let mut ocp_settings = ocp_settings.unwrap_or_else(|| OcpSettings::for_robot(&model));
        ocp_settings.n = settings.horizon;
        if let Some(dt) = settings.knot_dt_s {
            ocp_settings.dt = dt;
        }
        let knot_dt_s = ocp_settings.dt;
        if settings.tick_s > knot_dt_s + 1e-12 {
            return Err(SettingsError::new(
                "tick_s",
                format!(
                    "{} s is longer than the knot spacing {knot_dt_s} s",
                    settings.tick_s
                ),
            )
            .into());
        }
        let tasks = source.tasks();
        let task_names: Vec<String> = tasks.iter().map(|t| t.name.clone()).collect();
        let ocp = Ocp::new(model.clone(), tasks, ocp_settings)?;
        let params = ocp.new_params();
        let controller: Box<dyn Controller> = match settings.controller {
            ControllerKind::Wbmpc => {
                let mut cs = mpc_settings.unwrap_or_else(|| {
                    ControllerSettings::for_controls(model.base().n_controls(), model.nu())
                });
                cs.tick_s = settings.tick_s;
                Box::new(MpcController::new(
                    RtiSolver::new(
                        ocp,
                        settings.qp.build_with_budget(
                            settings.qp_max_iterations,
                            settings.qp_time_limit_s,
                        )?,
                    ),
                    cs,
                ))
            }
            ControllerKind::IkWbc => {
                let mut ik = IkWbcSettings::for_robot(&model);
                ik.tick_s = settings.tick_s;
                if let Some(k) = settings.ik_gain {
                    ik.task_gain = k;
                }
                Box::new(IkWbcController::new(
                    model.clone(),
                    ocp.tasks().to_vec(),
                    ik,
                )?)
            }
        };
        let x0 = model.default_state();
        let nu = model.nu();
        Ok(Session {
            kin: KinematicsData::new(&model),
            measured: Measurement::new(0.0, x0.clone()),
            predicted: Measurement::new(0.0, x0.clone()),
            command: Command::hold_at(&x0, nu),
            start_state: x0,
            model,
            source,
            controller,
            collision,
            params,
            task_names,
            settings,
            knot_dt_s,
            has_measurement: false,
            prepared_at: None,
            prepare_ms: 0.0,
            record: TickRecord::default(),
            plan_version: String::new(),
            plan_versions: Vec::new(),
            stage: String::new(),
            finished: None,
            counts: SessionCounts::default(),
            fault_messages: 0,
            pending: Vec::new(),
        })
    }

    /// Start where the world puts the robot (`robot_start`), arm at its ready posture.
    pub fn set_start_from(&mut self, world: &World) {
        let s = &world.robot_start;
        self.set_start_pose(s.xy_m.x, s.xy_m.y, s.yaw_rad);
    }

    /// The base starts at (x, y, yaw) (m, m, rad), the arm at its ready posture.
    pub fn set_start_pose(&mut self, x_m: f64, y_m: f64, yaw_rad: f64) {
        self.start_state[0] = x_m;
        self.start_state[1] = y_m;
        self.start_state[2] = yaw_rad;
    }

    /// The whole-body state a host should put its robot in before the first tick.
    pub fn start_state(&self) -> &DVector<f64> {
        &self.start_state
    }
    pub fn model(&self) -> &Arc<RobotModel> {
        &self.model
    }
    pub fn settings(&self) -> &SessionSettings {
        &self.settings
    }
    /// control period, s
    pub fn tick_s(&self) -> f64 {
        self.settings.tick_s
    }
    /// spacing of the horizon's knots, s (the one value the OCP and the plan sampling share)
    pub fn knot_dt_s(&self) -> f64 {
        self.knot_dt_s
    }
    /// N + 1
    pub fn n_knots(&self) -> usize {
        self.params.n_knots()
    }
    pub fn task_names(&self) -> &[String] {
        &self.task_names
    }
    pub fn behaviour_name(&self) -> String {
        self.source.name()
    }
    pub fn controller_name(&self) -> &'static str {
        self.controller.name()
    }
    /// the stage running now ("" before the first tick)
    pub fn stage(&self) -> &str {
        &self.stage
    }
    /// every plan version (content hash) that ran, with the time it took over, s
    pub fn plan_versions(&self) -> &[(String, f64)] {
        &self.plan_versions
    }
    pub fn counts(&self) -> &SessionCounts {
        &self.counts
    }
    /// the behaviour's verdict once it has finished
    pub fn finished(&self) -> Option<bool> {
        self.finished
    }
    /// the parameters of the last tick (W and references over the horizon)
    pub fn params(&self) -> &HorizonParams {
        &self.params
    }
    /// the obstacles the collision constraints saw in the last tick
    pub fn collision(&self) -> &CollisionWorld {
        &self.collision
    }
    /// the QP of the last tick and the backend's name (controllers that solve one)
    pub fn last_qp(&self) -> Option<(&OcpQp, &'static str)> {
        self.controller.last_qp()
    }

    /// Replace the running plan (the mechanism of `--watch`, callable from code): it takes over at the
    /// next stage boundary or now (`mode`); a plan whose tasks do not fit the running controller is
    /// refused and the running plan continues.
    pub fn swap_plan(&mut self, plan: Plan, mode: SwapMode) -> Result<(), SessionError> {
        // a refused plan is reported by the source with the next tick's record
        let r = self.source.swap(plan, mode, self.measured.t);
        // the parameters change at the next sampling: prepare again
        self.prepared_at = None;
        r.map_err(SessionError::Swap)
    }

    /// The RTI preparation for the measurement expected at time `t` (s): the next tick's time, the last
    /// measurement's plus `tick_s` (the controller's plan is shifted by one tick). Samples the plan at the state
    /// the controller predicts for `t` and linearise. Call it while waiting for the measurement; if the
    /// parameters turn out different once the measurement is seen (a stage switch), `feedback`
    /// prepares again. Before the first measurement there is nothing to predict from: a no-op.
    pub fn prepare(&mut self, t: f64) {
        if !self.has_measurement || self.finished.is_some() {
            return;
        }
        let start = Instant::now();
        self.controller.finish(&self.params);
        self.predicted.copy_from(&self.measured);
        self.predicted.t = t;
        let (_, x_ref) = self.controller.command();
        if x_ref.len() == self.predicted.x.len() && x_ref.iter().all(|v| v.is_finite()) {
            self.predicted.x.copy_from(x_ref);
        }
        let ee = self.model.world_from_ee(self.predicted.x.as_slice());
        self.sample(false, ee);
        self.prepared_at = Some(t);
        self.prepare_ms = start.elapsed().as_secs_f64() * 1e3;
    }

    /// Sample the parameters (from the measurement, or from the prediction) and prepare the
    /// controller with them.
    fn sample(&mut self, measured: bool, world_from_ee: Isometry3<f64>) {
        let obs = if measured {
            Observation::new(&self.measured, world_from_ee)
        } else {
            Observation::new(&self.predicted, world_from_ee)
        };
        let t = obs.t;
        self.collision
            .update(&obs.world_joints, self.source.allowed_contacts());
        if let Err(e) = self.source.sample(&obs, self.knot_dt_s, &mut self.params) {
            self.pending.push(Diagnostic {
                t,
                level: Level::Error,
                message: e,
            });
        }
        self.controller
            .prepare(&self.params, self.collision.obstacles());
    }

    /// The measurement is here: run the stage bookkeeping on it, solve at the measured state and
    /// return the command and the tick's record. A measurement of the wrong size is refused (the
    /// robot should then hold); anything else wrong with it (NaN, outside the limits) is the
    /// controller's to handle: it bridges with the last good plan, then stops safely.
    pub fn feedback(&mut self, m: &Measurement) -> Result<TickOutput<'_>, SessionError> {
        let start = Instant::now();
        if m.x.len() != self.model.nx() {
            return Err(SessionError::Measurement {
                t: m.t,
                message: format!(
                    "state has {} entries, the robot '{}' has {} (x, y, theta and {} joints)",
                    m.x.len(),
                    self.model.name(),
                    self.model.nx(),
                    self.model.n_arm()
                ),
            });
        }
        let first = !self.has_measurement;
        if !first && m.t.partial_cmp(&self.measured.t) != Some(std::cmp::Ordering::Greater) {
            return Err(SessionError::Measurement {
                t: m.t,
                message: format!(
                    "not newer than the last measurement (t = {} s): one feedback per measurement",
                    self.measured.t
                ),
            });
        }
        let base_speed = if first {
            0.0
        } else {
            let (dx, dy) = (m.x[0] - self.measured.x[0], m.x[1] - self.measured.x[1]);
            (dx * dx + dy * dy).sqrt() / (m.t - self.measured.t)
        };
        self.measured.copy_from(m);
        self.has_measurement = true;
        let world_from_ee = self.model.world_from_ee(m.x.as_slice());
        let mut diagnostics = Vec::new();
        let mut retarget = first;
        let mut finished = None;
        self.command.gripper = GripperCommand::Hold;
        let events = self
            .source
            .update(&Observation::new(&self.measured, world_from_ee));
        for ev in events {
            match ev {
                SourceEvent::StageStarted { name, .. } => {
                    self.stage = name;
                    retarget = true;
                }
                SourceEvent::Gripper(g) => self.command.gripper = g,
                SourceEvent::Finished { success } => {
                    if self.finished.is_none() {
                        finished = Some(success);
                        self.finished = Some(success);
                    }
                }
                SourceEvent::PlanVersion { version, t } => {
                    self.plan_versions.push((version.clone(), t));
                    self.plan_version = version;
                    retarget = true;
                }
                SourceEvent::Diagnostic(d) => diagnostics.push(d),
                SourceEvent::TimedOut { stage, t } => {
                    let ee_target = self.source.ee_reference().map(|r| r.translation.vector);
                    let short = ee_target.map(|p| (p - world_from_ee.translation.vector).norm());
                    let held = crate::diagnose::what_holds(
                        &self.model,
                        &self.collision,
                        &self.params,
                        &self.task_names,
                        &self.measured.x,
                        &mut self.kin,
                        ee_target,
                    );
                    let base_short = base_reference(&self.params)
                        .map(|[bx, by]| (bx - self.measured.x[0]).hypot(by - self.measured.x[1]));
                    let short = match (short, base_short) {
                        (Some(e), Some(b)) => format!(
                            ", the EE {:.1} cm and the base {:.1} cm from their references",
                            e * 1e2,
                            b * 1e2
                        ),
                        (Some(e), None) => format!(", the EE {:.1} cm from its reference", e * 1e2),
                        (None, Some(b)) => {
                            format!(", the base {:.1} cm from its reference", b * 1e2)
                        }
                        (None, None) => String::new(),
                    };
                    diagnostics.push(Diagnostic {
                        t,
                        level: Level::Warning,
                        message: format!("stage '{stage}' timed out{short}: {held}"),
                    });
                }
            }
        }
        let prepared_now = self
            .prepared_at
            .is_some_and(|tp| (tp - m.t).abs() <= 0.5 * self.settings.tick_s);
        let mut prepare_ms = self.prepare_ms;
        if retarget || !prepared_now {
            let late = Instant::now();
            if !first {
                self.controller.finish(&self.params);
                if self.finished.is_none() || finished.is_some() {
                    self.counts.late_preparations += 1;
                }
            }
            self.sample(true, world_from_ee);
            prepare_ms = late.elapsed().as_secs_f64() * 1e3;
        }
        diagnostics.append(&mut self.pending);
        self.prepared_at = None;
        self.prepare_ms = 0.0;
        let report =
            self.controller
                .feedback(&self.measured.x, &self.params, self.collision.obstacles());
        {
            let (u, x_ref) = self.controller.command();
            self.command.u.copy_from(u);
            self.command.x_ref.copy_from(x_ref);
        }
        let feedback_ms = start.elapsed().as_secs_f64() * 1e3;
        // everything below is the record of the tick: the command is ready
        self.counts.ticks += 1;
        let t = m.t;
        if report.mode != ControlMode::Tracking {
            self.counts.solver_failures += 1;
            if self.fault_messages < MAX_FAULT_MESSAGES {
                self.fault_messages += 1;
                let what = match (report.qp_status, report.mode) {
                    (_, ControlMode::Stopped) => "stopped".to_string(),
                    (Some(s), mode) => format!("QP {}, controller {}", s.as_str(), mode.as_str()),
                    (None, mode) => format!("controller {}", mode.as_str()),
                };
                diagnostics.push(Diagnostic {
                    t,
                    level: if matches!(report.mode, ControlMode::Holding) {
                        Level::Warning
                    } else {
                        Level::Error
                    },
                    message: {
                        let mut message = match &report.fault {
                            Some(f) => format!("{what}: {f}"),
                            None => what,
                        };
                        // a failed QP (not the ramp of a stop already under way): say why
                        let failed_qp = report.fault.is_some()
                            || report.qp_status.is_some_and(|s| !s.is_usable());
                        if failed_qp {
                            let causes = crate::diagnose::likely_causes(
                                &self.model,
                                &self.collision,
                                &self.params,
                                &self.task_names,
                                &m.x,
                                &mut self.kin,
                            );
                            if !causes.is_empty() {
                                message.push_str("; likely cause: ");
                                message.push_str(&causes.join("; "));
                            }
                        }
                        message
                    },
                });
            }
        }
        let r = &mut self.record;
        r.t = t;
        r.x.clear();
        r.x.extend_from_slice(m.x.as_slice());
        r.u.clear();
        r.u.extend_from_slice(self.command.u.as_slice());
        r.gripper = self.command.gripper;
        r.ee_position = world_from_ee.translation.vector.into();
        r.ee_reference = self
            .source
            .ee_reference()
            .map(|p| p.translation.vector.into());
        r.base_reference = base_reference(&self.params);
        reference_paths(
            &self.params,
            &mut r.ee_reference_path,
            &mut r.base_reference_path,
        );
        r.manipulability = self
            .model
            .manipulability(&m.x.as_slice()[3..], 0.0, &mut self.kin);
        r.base_speed_mps = base_speed;
        let (clearance, pair) = self.collision.clearance(&self.model, &m.x, &mut self.kin);
        r.clearance_m = clearance;
        r.clearance_pair = pair.map_or_else(String::new, |pair| {
            let (a, b) = self.collision.pair_names(&self.model, pair);
            let margin = self.model.collision().margin_for(pair);
            format!("{a} and {b}, margin {margin} m")
        });
        r.prepare_ms = prepare_ms;
        r.feedback_ms = feedback_ms;
        r.solve_ms =
            (report.timings.prepare_s + report.timings.qp_s + report.timings.damping_s) * 1e3;
        r.qp_ms = report.timings.qp_s * 1e3;
        r.qp_iterations = report.timings.qp_iterations;
        r.lm_damping = self.controller.lm_damping();
        r.qp_status = report.qp_status;
        r.mode = report.mode;
        r.stage.clone_from(&self.stage);
        r.plan_version.clone_from(&self.plan_version);
        r.world_joints.clone_from(&m.world_joints);
        r.grasped = m.grasped;
        r.contacts.clone_from(&m.contacts);
        r.allowed_contacts.clear();
        r.allowed_contacts
            .extend_from_slice(self.source.allowed_contacts());
        r.weights.clear();
        for i in 0..self.params.weights.n_tasks() {
            r.weights
                .extend_from_slice(self.params.weights.row(TaskId(i)));
        }
        r.task_costs.clear();
        r.task_costs.extend_from_slice(self.controller.task_costs());
        r.predicted_x.clear();
        if let Some(tr) = self.controller.predicted() {
            for x in &tr.x {
                r.predicted_x.extend_from_slice(x.as_slice());
            }
        }
        r.diagnostics = diagnostics;
        Ok(TickOutput {
            command: &self.command,
            record: &self.record,
            finished,
        })
    }

    /// `prepare(m.t)` then `feedback(m)`: for hosts that do not overlap the preparation with the wait
    /// for the measurement (the numbers are the same; the measurement-to-command latency is not).
    pub fn tick(&mut self, m: &Measurement) -> Result<TickOutput<'_>, SessionError> {
        self.prepare(m.t);
        self.feedback(m)
    }
}

/// The references over the horizon of the first EE-pose task and the first base-position task that
/// are weighted at some knot (into reused buffers: cleared, then one entry per knot).
fn reference_paths(params: &HorizonParams, ee: &mut Vec<[f64; 3]>, base: &mut Vec<[f64; 2]>) {
    ee.clear();
    base.clear();
    for (i, refs) in params.refs.iter().enumerate() {
        if !params.weights.row(TaskId(i)).iter().any(|w| *w > 0.0) {
            continue;
        }
        match refs.first() {
            Some(TaskReference::Pose(_)) if ee.is_empty() => {
                ee.extend(refs.iter().filter_map(|r| match r {
                    TaskReference::Pose(p) => {
                        Some([p.translation.x, p.translation.y, p.translation.z])
                    }
                    _ => None,
                }))
            }
            Some(TaskReference::Position2(_)) if base.is_empty() => {
                base.extend(refs.iter().filter_map(|r| match r {
                    TaskReference::Position2(p) => Some([p.x, p.y]),
                    _ => None,
                }))
            }
            _ => {}
        }
    }
}

/// (x, y) reference at knot 0 of the first base-position task with a positive weight there.
fn base_reference(params: &HorizonParams) -> Option<[f64; 2]> {
    params
        .refs
        .iter()
        .enumerate()
        .find_map(|(i, r)| match r.first() {
            Some(TaskReference::Position2(p))
                if params
                    .weights
                    .row(TaskId(i))
                    .first()
                    .is_some_and(|w| *w > 0.0) =>
            {
                Some([p.x, p.y])
            }
            _ => None,
        })
}
