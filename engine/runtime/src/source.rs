//! Where a session's per-tick parameters come from: a `ParamSource` turns what is observed into the
//! weight matrix and references of the horizon, and says when stages start, the gripper acts, and the
//! job ends. `PlanSource` runs a compiled Rhai plan (and takes new plans: hot reload); `ReachTarget`
//! is the built-in reach of `wbmpc run reach`.
use crate::tick_record::{Diagnostic, Level};
use nalgebra::{Isometry3, Translation3};
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use wbmpc_behaviour::{
    Observation, Plan, PlanRunner, PlanWatcher, StageEvent, SwapMode, WatchEvent,
};
use wbmpc_core::ocp::{HorizonParams, OrientationError, TaskId, TaskKind, TaskReference, TaskSpec};
use wbmpc_core::GripperCommand;

/// What a source reports from `update`.
#[derive(Clone, Debug, PartialEq)]
pub enum SourceEvent {
    StageStarted {
        name: String,
        t: f64,
    },
    Gripper(GripperCommand),
    /// the job is over; `success` is the source's own verdict
    Finished {
        success: bool,
    },
    Diagnostic(Diagnostic),
    /// a stage's end condition did not hold within its timeout (the session says what held the
    /// robot: `diagnose::what_holds`)
    TimedOut {
        stage: String,
        t: f64,
    },
    /// this plan version (content hash) is active from `t`
    PlanVersion {
        version: String,
        t: f64,
    },
}

pub trait ParamSource: Send {
    /// the behaviour's name, for metrics
    fn name(&self) -> String;
    /// the tasks the controller is built for
    fn tasks(&self) -> Vec<TaskSpec>;
    /// Once per tick with the measurement: stage bookkeeping, end conditions, plan swaps.
    fn update(&mut self, obs: &Observation<'_>) -> Vec<SourceEvent>;
    /// Fill W and the references for knots k = 0..=N at times obs.t + k dt. `obs` is the measurement,
    /// or before it arrives the state the controller predicts for its time.
    fn sample(
        &mut self,
        obs: &Observation<'_>,
        dt: f64,
        params: &mut HorizonParams,
    ) -> Result<(), String>;
    /// the EE reference at knot 0 of the last `sample`, if an EE task is weighted there
    fn ee_reference(&self) -> Option<Isometry3<f64>>;
    /// obstacles (names of `World::shape_names`) the collision constraints leave out in the stage
    /// running now, where contact is the point (the base blocking a door leaf)
    fn allowed_contacts(&self) -> &[String] {
        &[]
    }
    /// Take a new plan (hot reload) at time `t` (s). Sources that do not run plans refuse.
    fn swap(&mut self, _plan: Plan, _mode: SwapMode, _t: f64) -> Result<(), String> {
        Err(format!(
            "the '{}' behaviour does not run plans",
            self.name()
        ))
    }
}

/// A compiled behaviour plan, run by a `PlanRunner`; new plans arrive from code (`swap`) or from a
/// file watcher (`watch`).
pub struct PlanSource {
    runner: PlanRunner,
    /// the file watcher (kept alive while the source runs) and the plans it compiles
    watcher: Option<(PlanWatcher, Receiver<WatchEvent>)>,
    swap_mode: SwapMode,
    ee_task: Option<usize>,
    ee_ref: Option<Isometry3<f64>>,
    started: bool,
    /// the last swap was refused: an edit that restores the running plan says so
    last_reload_failed: bool,
    events: Vec<SourceEvent>,
}

impl PlanSource {
    pub fn new(plan: Plan) -> Self {
        let runner = PlanRunner::new(Arc::new(plan));
        let ee_task = runner
            .tasks()
            .iter()
            .position(|t| matches!(t.kind, TaskKind::EePose { .. } | TaskKind::EePosition));
        PlanSource {
            runner,
            watcher: None,
            swap_mode: SwapMode::AtStageBoundary,
            ee_task,
            ee_ref: None,
            started: false,
            last_reload_failed: false,
            events: Vec::new(),
        }
    }
    /// Take the plans a `PlanWatcher` compiles (each save of the file), swapped in `mode`.
    pub fn watch(
        mut self,
        watcher: PlanWatcher,
        events: Receiver<WatchEvent>,
        mode: SwapMode,
    ) -> Self {
        self.watcher = Some((watcher, events));
        self.swap_mode = mode;
        self
    }
    pub fn runner(&self) -> &PlanRunner {
        &self.runner
    }

    fn offer(&mut self, plan: Plan, mode: SwapMode, t: f64) -> Result<(), String> {
        let hex = plan.version_hex();
        // the plan the run is heading for: the one waiting to take over, else the running one
        let current = self
            .runner
            .pending_version()
            .unwrap_or(self.runner.plan().version());
        if plan.version() == current {
            // an edit that undoes a broken one: nothing to swap
            if std::mem::take(&mut self.last_reload_failed) {
                let waiting = if self.runner.has_pending_swap() {
                    ", it still takes over at the next stage boundary"
                } else {
                    ""
                };
                self.events.push(SourceEvent::Diagnostic(Diagnostic {
                    t,
                    level: Level::Info,
                    message: format!(
                        "hot reload: fixed, running plan unchanged (plan {hex}{waiting})"
                    ),
                }));
            }
            return Ok(());
        }
        match self.runner.swap(Arc::new(plan), mode) {
            Ok(()) => {
                let message = format!(
                    "hot reload: plan {hex} accepted ({})",
                    match mode {
                        SwapMode::AtStageBoundary => "takes over at the next stage boundary",
                        SwapMode::Immediately => "takes over now",
                    }
                );
                self.last_reload_failed = false;
                self.events.push(SourceEvent::Diagnostic(Diagnostic {
                    t,
                    level: Level::Info,
                    message,
                }));
                Ok(())
            }
            Err(e) => {
                self.rejected(t, &e.to_string());
                Err(e.to_string())
            }
        }
    }

    fn rejected(&mut self, t: f64, why: &str) {
        self.last_reload_failed = true;
        self.events.push(SourceEvent::Diagnostic(Diagnostic {
            t,
            level: Level::Warning,
            message: format!("hot reload rejected, the running plan continues: {why}"),
        }));
    }
}

impl ParamSource for PlanSource {
    fn name(&self) -> String {
        self.runner.plan().name().to_string()
    }
    fn tasks(&self) -> Vec<TaskSpec> {
        self.runner.tasks().to_vec()
    }
    fn update(&mut self, obs: &Observation<'_>) -> Vec<SourceEvent> {
        let mut out = std::mem::take(&mut self.events);
        if !self.started {
            self.started = true;
            out.push(SourceEvent::PlanVersion {
                version: self.runner.plan().version_hex(),
                t: obs.t,
            });
        }
        let arrived: Vec<WatchEvent> = match &self.watcher {
            Some((_, rx)) => rx.try_iter().collect(),
            None => Vec::new(),
        };
        for ev in arrived {
            match ev {
                Ok(plan) => {
                    let _ = self.offer(plan, self.swap_mode, obs.t);
                }
                Err(e) => self.rejected(obs.t, &e.to_string()),
            }
        }
        out.append(&mut self.events);
        for ev in self.runner.update(obs) {
            match ev {
                StageEvent::StageStarted { stage, t, .. } => {
                    out.push(SourceEvent::StageStarted { name: stage, t })
                }
                StageEvent::Gripper { command, .. } => out.push(SourceEvent::Gripper(command)),
                StageEvent::BehaviourFinished { ok, .. } => {
                    out.push(SourceEvent::Finished { success: ok })
                }
                StageEvent::TimedOut { stage, t } => out.push(SourceEvent::TimedOut { stage, t }),
                StageEvent::Aborted { stage, t } => out.push(SourceEvent::Diagnostic(Diagnostic {
                    t,
                    level: Level::Warning,
                    message: format!("stage '{stage}' aborted the behaviour: its abort_when held"),
                })),
                StageEvent::ConditionError { stage, message } => {
                    out.push(SourceEvent::Diagnostic(Diagnostic {
                        t: obs.t,
                        level: Level::Warning,
                        message: format!("stage '{stage}': {message}"),
                    }))
                }
                StageEvent::PlanSwapped { version, t } => {
                    let (_, stage) = self.runner.current_stage();
                    out.push(SourceEvent::Diagnostic(Diagnostic {
                        t,
                        level: Level::Info,
                        message: format!(
                            "hot reload: plan {version:016x} takes over at t = {t:.2} s in stage '{stage}'"
                        ),
                    }));
                    out.push(SourceEvent::PlanVersion {
                        version: format!("{version:016x}"),
                        t,
                    })
                }
                _ => {}
            }
        }
        out
    }
    fn sample(
        &mut self,
        obs: &Observation<'_>,
        dt: f64,
        params: &mut HorizonParams,
    ) -> Result<(), String> {
        self.runner
            .sample(obs.t, dt, obs, params)
            .map_err(|e| e.to_string())?;
        self.ee_ref = self.ee_task.and_then(|i| {
            (params.weights.get(TaskId(i), 0) > 0.0)
                .then(|| params.refs[i][0].world_pose(obs.x.as_slice()))
                .flatten()
        });
        Ok(())
    }
    fn ee_reference(&self) -> Option<Isometry3<f64>> {
        self.ee_ref
    }
    fn allowed_contacts(&self) -> &[String] {
        self.runner.allowed_contacts()
    }
    fn swap(&mut self, plan: Plan, mode: SwapMode, t: f64) -> Result<(), String> {
        self.offer(plan, mode, t)
    }
}

/// Built-in behaviour: reach an EE position target (orientation of the start pose), hold it until
/// `reach_s`, then optionally return to the start EE pose. Q = 10 I4, manipulability weight as given.
/// With `speed_mps` > 0 the EE position reference moves along the straight line from the start EE
/// position to the target (and back) at that speed and then holds; with 0 it is a step to the target.
pub struct ReachTarget {
    manipulability_weight: f64,
    target: [f64; 3],
    back: bool,
    reach_s: f64,
    speed_mps: f64,
    start: Option<Isometry3<f64>>,
    /// time of the first tick (where the reach leg's reference begins)
    t_start: f64,
    current: Option<Isometry3<f64>>,
    stage: &'static str,
    finished: bool,
    /// with `back`: the EE's closest approach to the target during the reach leg, m
    reach_leg_best: f64,
}

impl ReachTarget {
    /// `speed_mps`: speed of the EE reference along its line, m/s (0 = a step to the target)
    pub fn new(
        target: [f64; 3],
        back: bool,
        reach_s: f64,
        speed_mps: f64,
        manipulability_weight: f64,
    ) -> Self {
        ReachTarget {
            manipulability_weight,
            target,
            back,
            reach_s,
            speed_mps,
            start: None,
            t_start: 0.0,
            current: None,
            stage: "reach",
            finished: false,
            reach_leg_best: f64::INFINITY,
        }
    }
    /// Where the leg running at `t` goes (the target, or the start EE pose on the way back).
    fn goal_at(&self, t: f64) -> Isometry3<f64> {
        let start = self.start.unwrap_or_else(Isometry3::identity);
        if self.back && t >= self.reach_s {
            start
        } else {
            Isometry3::from_parts(
                Translation3::new(self.target[0], self.target[1], self.target[2]),
                start.rotation,
            )
        }
    }
    /// The EE reference at `t`: the goal itself (a step), or the point `speed_mps` (t - t_leg) along
    /// the straight line from where the leg began.
    fn pose_at(&self, t: f64) -> Isometry3<f64> {
        let goal = self.goal_at(t);
        if self.speed_mps <= 0.0 {
            return goal;
        }
        let (from, t0) = if self.back && t >= self.reach_s {
            (self.pose_at(self.reach_s - 1e-9), self.reach_s)
        } else {
            (self.start.unwrap_or_else(Isometry3::identity), self.t_start)
        };
        let d = goal.translation.vector - from.translation.vector;
        let len = d.norm();
        let a = if len <= 1e-9 {
            1.0
        } else {
            (self.speed_mps * (t - t0) / len).clamp(0.0, 1.0)
        };
        Isometry3::from_parts(
            Translation3::from(from.translation.vector + a * d),
            goal.rotation,
        )
    }
}

impl ParamSource for ReachTarget {
    fn name(&self) -> String {
        if self.back {
            "reach-and-back".into()
        } else {
            "reach".into()
        }
    }
    fn tasks(&self) -> Vec<TaskSpec> {
        vec![TaskSpec {
            name: "ee_pose".into(),
            kind: TaskKind::EePose {
                orientation: OrientationError::Trace,
            },
            q_diag: vec![10.0; 4],
        }]
    }
    fn update(&mut self, obs: &Observation<'_>) -> Vec<SourceEvent> {
        let mut ev = Vec::new();
        if self.start.is_none() {
            self.start = Some(obs.world_from_ee);
            self.t_start = obs.t;
            ev.push(SourceEvent::StageStarted {
                name: "reach".into(),
                t: obs.t,
            });
        }
        if self.back && self.stage == "reach" && obs.t < self.reach_s {
            // the way back succeeds only if the target was reached on the way there
            let there = self.goal_at(obs.t).translation.vector;
            let d = (obs.world_from_ee.translation.vector - there).norm();
            self.reach_leg_best = self.reach_leg_best.min(d);
        }
        if self.back && self.stage == "reach" && obs.t >= self.reach_s {
            self.stage = "back";
            ev.push(SourceEvent::StageStarted {
                name: "back".into(),
                t: obs.t,
            });
        }
        let end = if self.back {
            2.0 * self.reach_s
        } else {
            self.reach_s
        };
        if !self.finished && obs.t >= end - 1e-9 {
            self.finished = true;
            let err = (obs.world_from_ee.translation.vector
                - self.goal_at(obs.t).translation.vector)
                .norm();
            let reached = !self.back || self.reach_leg_best <= 0.02;
            ev.push(SourceEvent::Finished {
                success: err <= 0.02 && reached,
            });
        }
        ev
    }
    fn sample(
        &mut self,
        obs: &Observation<'_>,
        dt: f64,
        params: &mut HorizonParams,
    ) -> Result<(), String> {
        if self.start.is_none() {
            // sampled before the first update (a preparation): start where the EE is
            self.start = Some(obs.world_from_ee);
            self.t_start = obs.t;
        }
        let n = params.n_knots() - 1;
        for k in 0..=n {
            let pose = self.pose_at(obs.t + k as f64 * dt);
            params.refs[0][k] = TaskReference::Pose(pose);
            params
                .weights
                .set(TaskId(0), k, if k == n { 10.0 } else { 1.0 });
        }
        params
            .manipulability_weight
            .fill(self.manipulability_weight);
        self.current = Some(self.pose_at(obs.t));
        Ok(())
    }
    fn ee_reference(&self) -> Option<Isometry3<f64>> {
        self.current
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn started(back: bool, speed: f64) -> ReachTarget {
        let mut r = ReachTarget::new([1.0, 0.0, 0.6], back, 10.0, speed, 0.01);
        r.start = Some(Isometry3::from_parts(
            Translation3::new(-1.0, 0.0, 0.6),
            UnitQuaternion::from_euler_angles(3.0, 0.1, 0.2),
        ));
        r
    }

    #[test]
    fn reference_moves_along_the_line_at_the_speed_then_holds() {
        let r = started(true, 0.5);
        let start = r.start.unwrap();
        let x = |t: f64| r.pose_at(t).translation.vector.x;
        assert!((x(0.0) + 1.0).abs() < 1e-12);
        assert!((x(2.0) - 0.0).abs() < 1e-12, "{}", x(2.0));
        assert!((x(4.0) - 1.0).abs() < 1e-12);
        assert!((x(9.0) - 1.0).abs() < 1e-12, "holds at the target");
        assert!((x(12.0) - 0.0).abs() < 1e-9, "back leg from the target");
        assert!((x(20.0) + 1.0).abs() < 1e-9, "back at the start");
        assert!(r.pose_at(3.0).rotation.angle_to(&start.rotation) < 1e-12);
        assert!((r.goal_at(1.0).translation.vector.x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn speed_zero_is_a_step_to_the_target() {
        let r = started(false, 0.0);
        assert!((r.pose_at(0.0).translation.vector.x - 1.0).abs() < 1e-12);
    }
}
