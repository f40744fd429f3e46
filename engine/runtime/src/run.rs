//! `run_to_end`: the loop every simulator host shares (the CLI's `run`, the experiments, the tests,
//! the examples): feedback on the measurement, hand the record to the host, prepare the next tick, step
//! the robot; until the behaviour finishes, the time runs out, the controller stops safely or the robot
//! reports an error. Then the run's metrics from its records.
use crate::door::DoorTracker;
use crate::metrics::{summarize_run, RunMetrics, StageSpan};
use crate::session::{Session, SessionError};
use crate::tick_record::{Diagnostic, Level, TickRecord};
use std::path::PathBuf;
use std::time::Instant;
use wbmpc_core::solver::ControlMode;
use wbmpc_core::world::World;
use wbmpc_sim::{SimBackend, SimError};

/// An external force on a robot link: `force_n` (world frame) from `t_s` for `duration_s`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Push {
    pub t_s: f64,
    pub link: String,
    pub force_n: [f64; 3],
    pub duration_s: f64,
}

impl std::str::FromStr for Push {
    type Err = String;
    /// `t,link,fx,fy,fz,duration` e.g. `5,base_link,0,60,0,0.5`
    fn from_str(s: &str) -> Result<Self, String> {
        let p: Vec<&str> = s.split(',').map(str::trim).collect();
        let bad = || {
            format!("push '{s}' must be t_s,link,fx_n,fy_n,fz_n,duration_s (e.g. 5,base_link,0,60,0,0.5)")
        };
        if p.len() != 6 {
            return Err(bad());
        }
        let num = |i: usize| {
            p[i].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(bad)
        };
        let push = Push {
            t_s: num(0)?,
            link: p[1].to_string(),
            force_n: [num(2)?, num(3)?, num(4)?],
            duration_s: num(5)?,
        };
        if push.t_s < 0.0 || push.duration_s <= 0.0 {
            return Err(bad());
        }
        Ok(push)
    }
}

/// How `run_to_end` runs a session.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// stop after this much time, s; default 60
    pub max_duration_s: f64,
    /// pace the loop to wall-clock time (for backends that do not pace themselves); default false
    pub realtime: bool,
    /// external pushes (physics backends), in any order
    pub pushes: Vec<Push>,
    /// write QPs here as JSON (`wbmpc qp replay FILE`): every failed one, and every n-th tick's
    pub dump_qp: Option<(PathBuf, Option<usize>)>,
    /// the world, for its task checks (the door's success criteria)
    pub world: Option<World>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            max_duration_s: 60.0,
            realtime: false,
            pushes: Vec::new(),
            dump_qp: None,
            world: None,
        }
    }
}

/// What a run produced: its metrics and every tick's record.
pub struct RunOutcome {
    pub metrics: RunMetrics,
    pub records: Vec<TickRecord>,
    pub task_names: Vec<String>,
}

/// Why a run could not run (its outcome, including a robot that failed mid-run, is in `RunOutcome`).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    #[error(transparent)]
    Session(#[from] SessionError),
    /// the robot could not be put at its start state
    #[error("cannot start the robot: {0}")]
    Start(SimError),
    #[error("max_duration_s {0} must be finite and > 0")]
    Duration(f64),
}

/// Run `session` on `backend` until the behaviour finishes (or the time limit, a safe stop, a robot
/// error). `on_tick` sees every record as it is made (progress, recorders); it must not block.
pub fn run_to_end(
    session: &mut Session,
    backend: &mut dyn SimBackend,
    options: RunOptions,
    on_tick: &mut dyn FnMut(&TickRecord),
) -> Result<RunOutcome, RunError> {
    let RunOptions {
        max_duration_s,
        realtime,
        mut pushes,
        dump_qp,
        world,
    } = options;
    if !(max_duration_s.is_finite() && max_duration_s > 0.0) {
        return Err(RunError::Duration(max_duration_s));
    }
    pushes.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    let tick_s = session.tick_s();
    let model = session.model().clone();
    let mut meas = backend
        .reset(session.start_state())
        .map_err(RunError::Start)?;
    let mut door = world.as_ref().and_then(|w| DoorTracker::new(&model, w));
    let mut records: Vec<TickRecord> = Vec::new();
    let mut stages: Vec<StageSpan> = Vec::new();
    let mut diagnostics: Vec<String> = Vec::new();
    let mut success = false;
    let mut end_reason = "time_limit".to_string();
    let mut next_push = 0;
    let max_ticks = (max_duration_s / tick_s).round() as usize;
    let wall = Instant::now();
    let t0 = meas.t;
    for tick in 0..max_ticks {
        let t = meas.t;
        let out = session.feedback(&meas)?;
        let mut record = out.record.clone();
        let finished = out.finished;
        let command = out.command.clone();
        if stages.last().is_none_or(|s| s.name != record.stage) {
            if let Some(last) = stages.last_mut() {
                last.end_s = t;
            }
            stages.push(StageSpan {
                name: record.stage.clone(),
                start_s: t,
                end_s: t,
            });
        }
        if let Some(d) = door.as_mut() {
            d.observe(&record);
        }
        if let Some(ok) = finished {
            // the tick that saw the end is recorded; its command is not sent
            diagnostics.extend(record.diagnostics.iter().map(|d| d.to_string()));
            on_tick(&record);
            records.push(record);
            success = ok;
            end_reason = "finished".into();
            break;
        }
        if let Some((dir, every)) = &dump_qp {
            dump_qp_of(session, dir, *every, tick, &mut record);
        }
        while next_push < pushes.len() && pushes[next_push].t_s <= t + 1e-9 {
            let p = &pushes[next_push];
            next_push += 1;
            let message = match backend.apply_force(&p.link, p.force_n, p.duration_s) {
                Ok(true) => format!(
                    "push {:?} N on {} for {} s",
                    p.force_n, p.link, p.duration_s
                ),
                Ok(false) => format!(
                    "the {} simulator has no physics: push ignored",
                    backend.name()
                ),
                Err(e) => format!("push failed: {e}"),
            };
            record.diagnostics.push(Diagnostic {
                t,
                level: Level::Info,
                message,
            });
        }
        diagnostics.extend(record.diagnostics.iter().map(|d| d.to_string()));
        on_tick(&record);
        let stopped = record.mode == ControlMode::Stopped;
        records.push(record);
        if stopped {
            end_reason = "safe_stop".into();
            break;
        }
        // the preparation of the next tick happens before its measurement
        session.prepare(t + tick_s);
        meas = match backend.step(&command, tick_s) {
            Ok(m) => m,
            Err(e) => {
                end_reason = format!("sim_error: {e}");
                diagnostics.push(format!("t = {t:.2} s: {e}"));
                break;
            }
        };
        if realtime {
            let ahead = (meas.t - t0) - wall.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(std::time::Duration::from_secs_f64(ahead));
            }
        }
    }
    if let Some(last) = stages.last_mut() {
        last.end_s = meas.t;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let mut metrics = summarize_run(
        session.behaviour_name(),
        session.controller_name(),
        backend.name(),
        world.as_ref().map_or_else(String::new, |w| w.name.clone()),
        success,
        end_reason,
        meas.t,
        wall_s,
        stages,
        records
            .iter()
            .filter(|r| r.mode != ControlMode::Tracking)
            .count(),
        diagnostics,
        &model,
        &records,
    );
    metrics.plan_versions = session
        .plan_versions()
        .iter()
        .map(|(v, t)| format!("{v}@{t:.2}s"))
        .collect();
    let finished_ok = metrics.end_reason == "finished" && metrics.success;
    metrics.door = door.map(|d| {
        d.finish(
            metrics.duration_s,
            metrics.joint_limit_violation_max,
            finished_ok,
        )
    });
    Ok(RunOutcome {
        metrics,
        records,
        task_names: session.task_names().to_vec(),
    })
}

/// Dump this tick's QP when it failed, or every `every`-th tick; a failed write is a diagnostic.
fn dump_qp_of(
    session: &Session,
    dir: &std::path::Path,
    every: Option<usize>,
    tick: usize,
    record: &mut TickRecord,
) {
    let Some(status) = record.qp_status else {
        return;
    };
    let periodic = every.is_some_and(|n| n > 0 && tick % n == 0);
    if status.is_usable() && !periodic {
        return;
    }
    let Some((qp, backend)) = session.last_qp() else {
        return;
    };
    let label = format!("t{:08.3}s_tick{tick}_{}", record.t, status.as_str());
    let dump = wbmpc_core::qp::dump::QpDump::new(label.clone(), qp.clone())
        .with_result(backend, status, None);
    if let Err(e) = std::fs::create_dir_all(dir)
        .map_err(|e| e.to_string())
        .and_then(|()| {
            dump.save(&dir.join(format!("{label}.json")))
                .map_err(|e| e.to_string())
        })
    {
        record.diagnostics.push(Diagnostic {
            t: record.t,
            level: Level::Warning,
            message: format!("cannot dump the QP: {e}"),
        });
    }
}
