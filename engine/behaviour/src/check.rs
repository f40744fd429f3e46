//! `check_file`: compile, validate and dry-run a behaviour's stage timeline without a robot, for
//! `wbmpc check` (CI of behaviour repositories). The dry run assumes every end condition holds as
//! soon as it may, samples the horizon every tick and checks every weight and reference is usable.
use crate::compile::BehaviourEngine;
use crate::context::ScriptContext;
use crate::error::{Origin, ScriptError, ScriptErrorKind};
use crate::plan::{short, EndRule, GripperCommand, Plan};
use crate::runner::{Observation, PlanRunner, StageEvent};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use wbmpc_core::ocp::{TaskReference, TaskSpec};
use wbmpc_core::Measurement;

/// One stage as the dry run saw it.
#[derive(Clone, Debug, PartialEq)]
pub struct StageSummary {
    pub name: String,
    /// start in the dry run, s (NaN if the dry run never got there)
    pub start_s: f64,
    /// the start waits on an earlier stage's condition: `start_s` is only the earliest possible
    pub conditional_start: bool,
    /// how it ends, e.g. "after 7 s" or "when door/hinge > 1 (timeout 20 s)"
    pub ends: String,
    /// active tasks with their weight at the stage start
    pub tasks: Vec<(String, f64)>,
    pub on_start: Vec<GripperCommand>,
    pub on_end: Vec<GripperCommand>,
}

/// What `wbmpc check` prints.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckReport {
    pub behaviour: String,
    pub version: String,
    pub files: Vec<PathBuf>,
    pub tasks: Vec<TaskSpec>,
    pub stages: Vec<StageSummary>,
    /// when the dry run's last stage ended (None if it never ends)
    pub duration_s: Option<f64>,
    /// horizons sampled and checked
    pub horizons_checked: usize,
    /// what the compile warned about (a library folder without library.toml)
    pub warnings: Vec<String>,
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "behaviour '{}' (plan {}): {} stages, {} tasks",
            self.behaviour,
            self.version,
            self.stages.len(),
            self.tasks.len()
        )?;
        for t in &self.tasks {
            let q: Vec<String> = t.q_diag.iter().map(|q| short(*q)).collect();
            writeln!(f, "  task {:<16} Q = [{}]", t.name, q.join(", "))?;
        }
        for s in &self.stages {
            let tasks: Vec<String> = s
                .tasks
                .iter()
                .map(|(n, w)| format!("{n} x{}", short(*w)))
                .collect();
            let start = match (s.conditional_start, s.start_s.is_finite()) {
                (false, true) => format!("{:>7.2} s", s.start_s),
                (true, true) => format!(">= {:.2} s", s.start_s),
                (_, false) => "    later".to_string(),
            };
            writeln!(
                f,
                "  {start:>10}  {:<14} {}; {}",
                s.name,
                s.ends,
                tasks.join(", ")
            )?;
        }
        match self.duration_s {
            Some(d) => writeln!(
                f,
                "  ends at {d:.2} s (dry run: conditions assumed to hold as early as allowed, once the stage's tracks are done)"
            )?,
            None => writeln!(f, "  the last stage runs until stopped")?,
        }
        write!(
            f,
            "  {} horizons sampled, all weights and references finite",
            self.horizons_checked
        )?;
        for w in &self.warnings {
            write!(f, "\n  warning: {w}")?;
        }
        Ok(())
    }
}

/// Compile, validate and dry-run `path`.
pub fn check_file(path: &Path, ctx: &ScriptContext) -> Result<CheckReport, ScriptError> {
    let plan = BehaviourEngine::new(ctx.clone()).compile_file(path)?;
    dry_run(Arc::new(plan), ctx)
}

pub(crate) fn dry_run(plan: Arc<Plan>, ctx: &ScriptContext) -> Result<CheckReport, ScriptError> {
    const TICK: f64 = 0.01;
    const DT: f64 = 0.1;
    const KNOTS: usize = 21;
    let mut runner = PlanRunner::new(plan.clone());
    runner.assume_conditions_hold(true);
    let mut params = runner.new_params(KNOTS);
    let mut measured = Measurement::new(0.0, ctx.robot.start_x.clone());
    measured.world_joints = ctx.world.initial_joints();
    let total: f64 = plan
        .stages()
        .iter()
        .map(|s| match &s.end {
            EndRule::Never => 1.0,
            EndRule::After(d) => *d,
            EndRule::When {
                earliest, timeout, ..
            } => {
                earliest.max(
                    timeout.min(
                        s.tasks
                            .iter()
                            .map(|t| t.reference.duration())
                            .fold(0.0, f64::max),
                    ),
                ) + 1.0
            }
        })
        .sum();
    let names: Vec<String> = plan.tasks().iter().map(|t| t.name.clone()).collect();
    let mut starts: Vec<f64> = vec![f64::NAN; plan.stages().len()];
    let mut duration = None;
    let mut horizons = 0;
    // 10 ms ticks, coarser for very long behaviours (at most ~50 000 horizons)
    let step = TICK.max((total + 2.0) / 50_000.0);
    let ticks = ((total + 2.0) / step).ceil() as usize;
    for tick in 0..ticks {
        measured.t = tick as f64 * step;
        let obs = Observation::new(&measured, ctx.robot.world_from_ee_start);
        for e in runner.update(&obs) {
            match e {
                StageEvent::StageStarted { index, t, .. } => starts[index] = t,
                StageEvent::BehaviourFinished { t, .. } => duration = Some(t),
                _ => {}
            }
        }
        let (idx, _) = runner.current_stage();
        let stage_origin = plan.stages()[idx].origin.clone();
        let fail =
            |msg: String| ScriptError::new(ScriptErrorKind::Validation, stage_origin.clone(), msg);
        runner
            .sample(obs.t, DT, &obs, &mut params)
            .map_err(|e| fail(e.to_string()))?;
        horizons += 1;
        params
            .weights
            .validate(&names)
            .map_err(|e| fail(format!("dry run at {:.2} s: {e}", obs.t)))?;
        for (i, refs) in params.refs.iter().enumerate() {
            for (k, r) in refs.iter().enumerate() {
                if !reference_is_finite(r) {
                    return Err(fail(format!(
                        "dry run at {:.2} s: reference of task '{}' at knot {k} is not finite",
                        obs.t, names[i]
                    )));
                }
            }
        }
        if duration.is_some() {
            break;
        }
    }
    let stages = plan
        .stages()
        .iter()
        .enumerate()
        .map(|(i, s)| StageSummary {
            name: s.name.clone(),
            start_s: starts[i],
            conditional_start: plan.stages()[..i]
                .iter()
                .any(|p| !matches!(p.end, EndRule::After(_))),
            ends: match &s.end {
                EndRule::Never => "runs until stopped".into(),
                EndRule::After(d) => format!("after {} s", seconds(*d)),
                EndRule::When {
                    condition,
                    earliest,
                    timeout,
                    ..
                } if *earliest > 0.0 => {
                    format!(
                        "from {} s when {} (timeout {} s)",
                        seconds(*earliest),
                        condition.describe(),
                        seconds(*timeout)
                    )
                }
                EndRule::When {
                    condition, timeout, ..
                } => format!(
                    "when {} (timeout {} s)",
                    condition.describe(),
                    seconds(*timeout)
                ),
            },
            tasks: s
                .tasks
                .iter()
                .map(|t| (plan.tasks()[t.task.0].name.clone(), t.weight.at(0.0)))
                .collect(),
            on_start: s.on_start.clone(),
            on_end: s.on_end.clone(),
        })
        .collect::<Vec<_>>();
    if let Some(s) = stages.iter().find(|s| s.start_s.is_nan()) {
        let origin = plan
            .stages()
            .iter()
            .find(|p| p.name == s.name)
            .map(|p| p.origin.clone())
            .unwrap_or_else(|| Origin::new("<plan>", 0, 0));
        return Err(ScriptError::new(
            ScriptErrorKind::Validation,
            origin,
            format!("stage '{}' is never reached in the dry run", s.name),
        ));
    }
    Ok(CheckReport {
        behaviour: plan.name().to_string(),
        version: plan.version_hex(),
        files: plan.files().to_vec(),
        tasks: plan.tasks().to_vec(),
        stages,
        duration_s: duration,
        horizons_checked: horizons,
        warnings: plan.warnings().to_vec(),
    })
}

fn reference_is_finite(r: &TaskReference) -> bool {
    match r {
        TaskReference::Pose(p) | TaskReference::PoseInBase(p) => p
            .translation
            .vector
            .iter()
            .chain(p.rotation.coords.iter())
            .all(|v| v.is_finite()),
        TaskReference::Position2(p) => p.iter().all(|v| v.is_finite()),
        TaskReference::Heading(h) => h.is_finite(),
        TaskReference::Velocity(v) | TaskReference::Posture(v) => v.iter().all(|x| x.is_finite()),
    }
}

/// Seconds as a person writes them: at most 3 decimals, no trailing zeros (24, 0.5, 1.125).
fn seconds(s: f64) -> String {
    short((s * 1000.0).round() / 1000.0)
}

#[cfg(test)]
mod seconds_tests {
    #[test]
    fn seconds_are_rounded_for_people() {
        assert_eq!(super::seconds(23.999999999999996), "24");
        assert_eq!(super::seconds(0.5), "0.5");
        assert_eq!(super::seconds(1.125), "1.125");
        assert_eq!(super::seconds(2.0), "2");
    }
}
