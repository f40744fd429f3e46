//! Rhai behaviours as a run's parameter source: the world's frames for scripts, the script context
//! (robot facts, library search path), and `BehaviourSource`, which adapts a `PlanRunner` to the run
//! loop and swaps in hot-reloaded plans from a `PlanWatcher`.
use super::source::{ParamSource, RunObservation, SourceEvent};
use nalgebra::Isometry3;
use std::path::{Path, PathBuf};
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use wbmpc_behaviour::{
    GripperCommand, Observation, Plan, PlanRunner, PlanWatcher, RobotInfo, ScriptContext,
    StageEvent, SwapMode, WatchEvent,
};
use wbmpc_core::model::RobotModel;
use wbmpc_core::ocp::{HorizonParams, TaskId, TaskKind, TaskReference, TaskSpec};
use wbmpc_core::world::World;

/// Script context for `model` in `world`: libraries from the behaviour's folder (added by the engine),
/// `extra` folders (CLI flags), WBMPC_BEHAVIOUR_PATH, then the project's stdlib/.
pub fn script_context(
    model: &RobotModel,
    world: &World,
    extra: &[PathBuf],
    root: &Path,
) -> ScriptContext {
    let mut search: Vec<PathBuf> = extra.to_vec();
    search.extend(ScriptContext::default_search_path(Some(
        root.join("stdlib"),
    )));
    ScriptContext::new(
        RobotInfo::from_model(model),
        Arc::new(world.clone()),
        search,
    )
}

pub struct BehaviourSource {
    runner: PlanRunner,
    watcher: Option<(PlanWatcher, Receiver<WatchEvent>)>,
    swap_mode: SwapMode,
    ee_task: Option<usize>,
    ee_ref: Option<Isometry3<f64>>,
    started: bool,
    /// the runner's view of the last observation, refreshed in place
    obs: Observation,
}

impl BehaviourSource {
    pub fn new(
        plan: Plan,
        watcher: Option<(PlanWatcher, Receiver<WatchEvent>)>,
        swap_mode: SwapMode,
    ) -> Self {
        let runner = PlanRunner::new(Arc::new(plan));
        let ee_task = runner
            .tasks()
            .iter()
            .position(|t| matches!(t.kind, TaskKind::EePose { .. } | TaskKind::EePosition));
        BehaviourSource {
            runner,
            watcher,
            swap_mode,
            ee_task,
            ee_ref: None,
            started: false,
            obs: Observation {
                t: 0.0,
                x: nalgebra::DVector::zeros(0),
                world_from_ee: Isometry3::identity(),
                world_joints: Vec::new(),
                grasped: false,
                contacts: Vec::new(),
            },
        }
    }
    /// Parameters laid out for this behaviour's tasks.
    pub fn new_params(&self, n_knots: usize) -> HorizonParams {
        self.runner.new_params(n_knots)
    }
}

/// Copy the run's observation into the runner's, reusing its buffers (called every tick).
fn refresh(buf: &mut Observation, obs: &RunObservation) {
    buf.t = obs.t;
    if buf.x.len() == obs.x.len() {
        buf.x.copy_from(&obs.x);
    } else {
        buf.x = obs.x.clone();
    }
    buf.world_from_ee = obs.world_from_ee;
    buf.world_joints.clone_from(&obs.world_joints);
    buf.grasped = obs.grasped;
    buf.contacts.clone_from(&obs.contacts);
}

fn gripper(g: GripperCommand) -> wbmpc_sim::GripperCommand {
    match g {
        GripperCommand::Open => wbmpc_sim::GripperCommand::Open,
        GripperCommand::Close => wbmpc_sim::GripperCommand::Close,
    }
}

impl ParamSource for BehaviourSource {
    fn name(&self) -> String {
        self.runner.plan().name().to_string()
    }
    fn tasks(&self) -> Vec<TaskSpec> {
        self.runner.tasks().to_vec()
    }
    fn update(&mut self, obs: &RunObservation) -> Vec<SourceEvent> {
        let mut out = Vec::new();
        if !self.started {
            self.started = true;
            out.push(SourceEvent::PlanVersion {
                version: self.runner.plan().version_hex(),
                t: obs.t,
            });
        }
        if let Some((_, rx)) = &self.watcher {
            while let Ok(ev) = rx.try_recv() {
                match ev {
                    Ok(plan) => {
                        let hex = plan.version_hex();
                        match self.runner.swap(Arc::new(plan), self.swap_mode) {
                            Ok(()) => out.push(SourceEvent::Diagnostic(format!(
                                "t = {:.2} s: hot reload: plan {hex} accepted ({})",
                                obs.t,
                                match self.swap_mode {
                                    SwapMode::AtStageBoundary =>
                                        "takes over at the next stage boundary",
                                    SwapMode::Immediately => "took over now",
                                }
                            ))),
                            Err(e) => out.push(SourceEvent::Diagnostic(format!(
                                "t = {:.2} s: hot reload rejected, the running plan continues: {e}",
                                obs.t
                            ))),
                        }
                    }
                    Err(e) => out.push(SourceEvent::Diagnostic(format!(
                        "t = {:.2} s: hot reload rejected, the running plan continues: {e}",
                        obs.t
                    ))),
                }
            }
        }
        refresh(&mut self.obs, obs);
        for ev in self.runner.update(&self.obs) {
            match ev {
                StageEvent::StageStarted { stage, t, .. } => {
                    out.push(SourceEvent::StageStarted { name: stage, t })
                }
                StageEvent::Gripper { command, .. } => {
                    out.push(SourceEvent::Gripper(gripper(command)))
                }
                StageEvent::BehaviourFinished { ok, .. } => {
                    out.push(SourceEvent::Finished { success: ok })
                }
                StageEvent::TimedOut { stage, t } => out.push(SourceEvent::Diagnostic(format!(
                    "t = {t:.2} s: stage '{stage}' timed out"
                ))),
                StageEvent::ConditionError { stage, message } => out.push(SourceEvent::Diagnostic(
                    format!("stage '{stage}': {message}"),
                )),
                StageEvent::PlanSwapped { version, t } => out.push(SourceEvent::PlanVersion {
                    version: format!("{version:016x}"),
                    t,
                }),
                _ => {}
            }
        }
        out
    }
    fn sample(
        &mut self,
        obs: &RunObservation,
        dt: f64,
        params: &mut HorizonParams,
    ) -> Result<(), String> {
        refresh(&mut self.obs, obs);
        self.runner
            .sample(obs.t, dt, &self.obs, params)
            .map_err(|e| e.to_string())?;
        self.ee_ref = self.ee_task.and_then(|i| {
            match (&params.refs[i][0], params.weights.get(TaskId(i), 0) > 0.0) {
                (TaskReference::Pose(p), true) => Some(*p),
                _ => None,
            }
        });
        Ok(())
    }
    fn stage(&self) -> String {
        self.runner.current_stage().1.to_string()
    }
    fn ee_reference(&self) -> Option<Isometry3<f64>> {
        self.ee_ref
    }
    fn ignored_obstacles(&self) -> &[String] {
        self.runner.allowed_contacts()
    }
}
