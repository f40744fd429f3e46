//! `run_to_end`: the loop every simulator host shares (the CLI's `run`, the experiments, the tests,
//! the examples): feedback on the measurement, hand the record to the host, prepare the next tick, step
//! the robot; until the behaviour finishes, the time runs out, the controller stops safely or the robot
//! reports an error. Then the run's metrics from its records. Every way out of the loop with a robot
//! that still answers (an interruption the host asks for, a refused command, an invalid measured
//! state) goes through the safe stop: the controls ramp to zero at the controller's deceleration limits.
use crate::door::DoorTracker;
use crate::metrics::{RunFacts, RunMetrics, RunTally};
use crate::session::{Session, SessionError};
use crate::tick_record::{Diagnostic, Level, TickRecord};
use nalgebra::DVector;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;
use wbmpc_core::model::RobotModel;
use wbmpc_core::solver::controller::brake;
use wbmpc_core::solver::{ControlMode, ControllerSettings};
use wbmpc_core::world::World;
use wbmpc_core::{Command, Measurement};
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

/// A host's request to end a run early, e.g. from its signal handler: `run_to_end` then brakes the robot
/// through the safe stop and ends the run with end_reason "interrupted: SIGINT". Clones share the flag.
#[derive(Clone, Debug, Default)]
pub struct StopRequest(Arc<AtomicUsize>);

impl StopRequest {
    pub fn new() -> Self {
        StopRequest::default()
    }
    /// The flag itself, for a signal handler that stores the signal's number into it (non-zero: stop).
    pub fn flag(&self) -> &Arc<AtomicUsize> {
        &self.0
    }
    /// Ask the run to stop; `signal` names why (a signal number, e.g. 2 for SIGINT; any non-zero value).
    pub fn request(&self, signal: usize) {
        self.0.store(signal.max(1), Ordering::SeqCst);
    }
    /// The signal number a stop was requested with, if any.
    pub fn requested(&self) -> Option<usize> {
        match self.0.load(Ordering::SeqCst) {
            0 => None,
            n => Some(n),
        }
    }
}

/// "SIGINT" for 2, "SIGTERM" for 15, ... ("signal N" for the others).
pub fn signal_name(signal: usize) -> String {
    match signal {
        1 => "SIGHUP".into(),
        2 => "SIGINT".into(),
        3 => "SIGQUIT".into(),
        15 => "SIGTERM".into(),
        n => format!("signal {n}"),
    }
}

/// A safe stop gives up after this many ticks (4 s at 100 Hz: the slowest default ramp, a joint at
/// 2.6 rad/s braking at 5 rad/s^2, takes 0.52 s; a backend that keeps reporting motion is not waited for).
const SAFE_STOP_MAX_TICKS: usize = 400;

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
    /// set by the host to end the run early through the safe stop (Ctrl-C); None: never
    pub stop: Option<StopRequest>,
    /// keep every tick's record in `RunOutcome::records` (the figures of the experiments need them);
    /// default true. Without, the run's memory does not grow with its length: the metrics are
    /// gathered tick by tick (`RunTally`) and `on_tick` sees every record (`wbmpc run`, which
    /// records them in its MCAP).
    pub keep_records: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            max_duration_s: 60.0,
            realtime: false,
            pushes: Vec::new(),
            dump_qp: None,
            world: None,
            stop: None,
            keep_records: true,
        }
    }
}

/// What a run produced: its metrics and (with `RunOptions::keep_records`) every tick's record.
pub struct RunOutcome {
    pub metrics: RunMetrics,
    /// every tick's record, in order; empty unless `RunOptions::keep_records`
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
    /// a push on a link the robot does not have (checked before the run, whatever the backend)
    #[error("push on link '{link}': the robot '{robot}' has no such link (links: {known})")]
    PushLink {
        link: String,
        robot: String,
        known: String,
    },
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
        stop,
        keep_records,
    } = options;
    if !(max_duration_s.is_finite() && max_duration_s > 0.0) {
        return Err(RunError::Duration(max_duration_s));
    }
    check_push_links(session.model(), &pushes)?;
    pushes.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    let tick_s = session.tick_s();
    let model = session.model().clone();
    let mut meas = backend
        .reset(session.start_state())
        .map_err(RunError::Start)?;
    let mut door = world.as_ref().and_then(|w| DoorTracker::new(&model, w));
    let mut log = RunLog::new(RunTally::new(&model), keep_records);
    let mut contacts = crate::contacts::ContactTracker::new(&model);
    let mut diagnostics: Vec<String> = Vec::new();
    let mut success = false;
    let mut end_reason = "time_limit".to_string();
    let mut next_push = 0;
    let max_ticks = (max_duration_s / tick_s).round() as usize;
    let wall = Instant::now();
    let pacer = Pacer {
        realtime,
        wall,
        t0: meas.t,
    };
    for tick in 0..max_ticks {
        let t = meas.t;
        let out = session.feedback(&meas)?;
        let mut record = out.record.clone();
        let finished = out.finished;
        let command = out.command.clone();
        if let Some(d) = door.as_mut() {
            d.observe(&record);
        }
        contacts.observe(&record);
        if let Some(ok) = finished {
            // the tick that saw the end is recorded; its command is not sent
            diagnostics.extend(record.diagnostics.iter().map(|d| d.to_string()));
            on_tick(&record);
            log.push(record);
            success = ok;
            // a stage's timeout with on_timeout "abort" ends the behaviour unsuccessfully
            end_reason = if ok { "finished" } else { "aborted" }.into();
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
        log.push(record);
        if stopped {
            end_reason = "safe_stop".into();
            break;
        }
        if let Some(signal) = stop.as_ref().and_then(StopRequest::requested) {
            end_reason = format!("interrupted: {}", signal_name(signal));
            diagnostics.push(format!("t = {t:.2} s: {end_reason}"));
            let mut stopping = SafeStop::new(&model, &command, &meas, end_reason.clone());
            diagnostics.push(stopping.run(backend, tick_s, &mut meas, &mut log, &pacer, on_tick));
            break;
        }
        // the preparation of the next tick happens before its measurement
        session.prepare(t + tick_s);
        meas = match backend.step(&command, tick_s) {
            Ok(m) => m,
            Err(e) => {
                end_reason = format!("sim_error: {e}");
                diagnostics.push(format!("t = {t:.2} s: {e}"));
                if sim_still_answers(&e) {
                    // the robot is still there: brake it from the last command it took
                    let mut stopping = SafeStop::new(&model, &command, &meas, e.to_string());
                    diagnostics
                        .push(stopping.run(backend, tick_s, &mut meas, &mut log, &pacer, on_tick));
                }
                break;
            }
        };
        pacer.wait_for(meas.t);
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let (tally, records) = log.finish();
    let mut metrics = tally.finish(RunFacts {
        behaviour: session.behaviour_name(),
        controller: session.controller_name().to_string(),
        sim: backend.name().to_string(),
        world: world.as_ref().map_or_else(String::new, |w| w.name.clone()),
        success,
        end_reason,
        duration_s: meas.t,
        wall_s,
        diagnostics,
    });
    let contacts = contacts.finish();
    metrics.unintended_contacts = contacts.events;
    metrics.unintended_contact_spans = contacts.spans;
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
    // success means the task: a behaviour that finished content while a task check failed did not succeed
    if let Some(d) = metrics
        .door
        .as_ref()
        .filter(|d| !d.success && metrics.success)
    {
        metrics.success = false;
        metrics.diagnostics.push(format!(
            "the behaviour finished but the door check failed (far side {}, closed after {}, unintended contacts {}, joint limits ok {}, within time {})",
            d.far_side,
            d.closed_after,
            d.unintended_contacts.len(),
            d.joint_limits_ok,
            d.within_time
        ));
    }
    // the same for contacts no stage allows, in a run without the door's own contact check
    if metrics.door.is_none() && metrics.success && metrics.unintended_contacts > 0 {
        metrics.success = false;
        metrics
            .diagnostics
            .push(unintended_contacts_note(&metrics.unintended_contact_spans));
    }
    Ok(RunOutcome {
        metrics,
        records,
        task_names: session.task_names().to_vec(),
    })
}

/// The diagnostic of a run that finished but touched what no stage allows: the first three contact
/// spans, and how to allow a contact that is meant.
fn unintended_contacts_note(spans: &[crate::door::ContactSpan]) -> String {
    let mut parts: Vec<String> = spans
        .iter()
        .take(3)
        .map(|s| {
            format!(
                "{} against {} in stage '{}' (t = {:.2}-{:.2} s, {} ticks)",
                s.robot_link, s.other, s.stage, s.first_s, s.last_s, s.ticks
            )
        })
        .collect();
    if spans.len() > 3 {
        parts.push(format!("{} more", spans.len() - 3));
    }
    format!(
        "the behaviour finished but the robot touched what no stage allows: {} (a contact that is meant \
         needs allow_contact in its stage)",
        parts.join("; ")
    )
}

/// Paces a run to wall-clock time (`RunOptions::realtime`), the safe stop's braking included.
struct Pacer {
    realtime: bool,
    wall: Instant,
    /// sim time at the start, s
    t0: f64,
}

impl Pacer {
    /// Sleep until the wall clock has caught up with sim time `t` (at once without `realtime`).
    fn wait_for(&self, t: f64) {
        if !self.realtime {
            return;
        }
        let ahead = (t - self.t0) - self.wall.elapsed().as_secs_f64();
        if ahead > 0.0 {
            std::thread::sleep(std::time::Duration::from_secs_f64(ahead));
        }
    }
}

/// The records of a run as the loop hands them on: every one tallied for the metrics, kept whole
/// only with `RunOptions::keep_records`, and the last one always (a safe stop continues from it).
struct RunLog {
    tally: RunTally,
    records: Vec<TickRecord>,
    last: Option<TickRecord>,
    keep_records: bool,
}

impl RunLog {
    fn new(tally: RunTally, keep_records: bool) -> Self {
        RunLog {
            tally,
            records: Vec::new(),
            last: None,
            keep_records,
        }
    }
    fn push(&mut self, record: TickRecord) {
        self.tally.observe(&record);
        if let Some(previous) = self.last.replace(record) {
            if self.keep_records {
                self.records.push(previous);
            }
        }
    }
    fn last(&self) -> Option<&TickRecord> {
        self.last.as_ref()
    }
    /// The tally and the kept records.
    fn finish(mut self) -> (RunTally, Vec<TickRecord>) {
        if self.keep_records {
            self.records.extend(self.last.take());
        }
        (self.tally, self.records)
    }
}

/// Every push's link must be one of the robot's (a kinematic backend would ignore a misspelt one
/// silently, pybullet would refuse it only when the push is due).
fn check_push_links(model: &RobotModel, pushes: &[Push]) -> Result<(), RunError> {
    let tree = model.tree();
    match pushes.iter().find(|p| tree.link_index(&p.link).is_none()) {
        Some(p) => Err(RunError::PushLink {
            link: p.link.clone(),
            robot: model.name().to_string(),
            known: tree
                .links
                .iter()
                .map(|l| l.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        }),
        None => Ok(()),
    }
}

/// Errors after which the backend still answers (it refused one command or one state): a safe stop
/// can still brake the robot. A crash, a hang or a broken protocol leave no robot to brake.
fn sim_still_answers(e: &SimError) -> bool {
    matches!(e, SimError::InvalidCommand(_) | SimError::InvalidState(_))
}

/// The safe stop at the loop's level: the controller's braking ramp (`brake`, its default
/// deceleration limits) applied to the last command, the arm held at its measured position clamped
/// into its joint limits (a reference the simulator accepts), one recorded step per tick.
struct SafeStop {
    model: Arc<RobotModel>,
    command: Command,
    decel: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    why: String,
}

impl SafeStop {
    fn new(model: &Arc<RobotModel>, last: &Command, meas: &Measurement, why: String) -> SafeStop {
        let joints = model.arm_joints();
        let mut command = last.clone();
        command.gripper = wbmpc_core::GripperCommand::Hold;
        let mut stop = SafeStop {
            model: model.clone(),
            command,
            decel: ControllerSettings::for_controls(model.base().n_controls(), model.nu())
                .stop_decel,
            lower: joints.iter().map(|j| j.lower).collect(),
            upper: joints.iter().map(|j| j.upper).collect(),
            why,
        };
        stop.hold_at(&meas.x);
        stop
    }

    /// The reference: the measured state, its joints within their limits (a non-finite measurement
    /// keeps the previous reference).
    fn hold_at(&mut self, x: &DVector<f64>) {
        if x.len() != self.command.x_ref.len() || x.iter().any(|v| !v.is_finite()) {
            return;
        }
        self.command.x_ref.copy_from(x);
        for (j, q) in self.command.x_ref.iter_mut().skip(3).enumerate() {
            if let (Some(lo), Some(hi)) = (self.lower.get(j), self.upper.get(j)) {
                *q = q.clamp(*lo, *hi);
            }
        }
    }

    /// Brake to rest; returns what happened, for the run's diagnostics.
    fn run(
        &mut self,
        backend: &mut dyn SimBackend,
        tick_s: f64,
        meas: &mut Measurement,
        log: &mut RunLog,
        pacer: &Pacer,
        on_tick: &mut dyn FnMut(&TickRecord),
    ) -> String {
        let t0 = meas.t;
        let template = log.last().cloned();
        for k in 0..SAFE_STOP_MAX_TICKS {
            let moving = brake(&mut self.command.u, &self.decel, tick_s);
            match backend.step(&self.command, tick_s) {
                Ok(m) => *meas = m,
                Err(e) => {
                    return format!(
                        "t = {:.2} s: safe stop cut short after {k} ticks: the robot stopped answering: {e}",
                        meas.t
                    )
                }
            }
            self.hold_at(&meas.x);
            pacer.wait_for(meas.t);
            if let Some(mut r) = template.clone() {
                r.t = meas.t;
                r.x.clear();
                r.x.extend_from_slice(meas.x.as_slice());
                if meas.x.len() == self.model.nx() && meas.x.iter().all(|v| v.is_finite()) {
                    let world_from_ee = self.model.world_from_ee(meas.x.as_slice());
                    r.ee_position = world_from_ee.translation.vector.into();
                }
                r.u.clear();
                r.u.extend_from_slice(self.command.u.as_slice());
                r.mode = if moving {
                    ControlMode::Stopping
                } else {
                    ControlMode::Stopped
                };
                r.qp_status = None;
                r.run_stop = true;
                r.predicted_x.clear();
                r.contacts.clone_from(&meas.contacts);
                r.world_joints.clone_from(&meas.world_joints);
                r.grasped = meas.grasped;
                (
                    r.prepare_ms,
                    r.feedback_ms,
                    r.solve_ms,
                    r.qp_ms,
                    r.qp_iterations,
                ) = (0.0, 0.0, 0.0, 0.0, 0);
                r.diagnostics.clear();
                if k == 0 {
                    r.diagnostics.push(Diagnostic {
                        t: t0,
                        level: Level::Warning,
                        message: format!("safe stop: {}", self.why),
                    });
                }
                on_tick(&r);
                log.push(r);
            }
            if !moving {
                return format!(
                    "t = {:.2} s: safe stop: at rest after {:.2} s ({} ticks)",
                    meas.t,
                    meas.t - t0,
                    k + 1
                );
            }
        }
        format!(
            "t = {:.2} s: safe stop gave up after {SAFE_STOP_MAX_TICKS} ticks with the controls still moving",
            meas.t
        )
    }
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
    let periodic = every.is_some_and(|n| n > 0 && tick.is_multiple_of(n));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ReachTarget, SessionSettings};
    use wbmpc_sim::KinematicSim;

    fn panda() -> Arc<RobotModel> {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        Arc::new(RobotModel::resolve("panda-diffdrive", &robots).expect("robot"))
    }

    fn reach(model: &Arc<RobotModel>) -> Session {
        let source = ReachTarget::new([1.0, 0.4, 0.8], false, 8.0, 0.0, 0.01);
        Session::with_source(
            model.clone(),
            crate::CollisionWorld::empty(),
            Box::new(source),
            SessionSettings::default(),
        )
        .expect("session")
    }

    /// The kinematic robot, refusing every command from step `refuse_from` on with `refusal` until
    /// the controls it is sent are all zero (a simulator that reports an error but still answers).
    struct Refusing {
        inner: KinematicSim,
        steps: usize,
        refuse_from: usize,
        refusal: fn() -> SimError,
        refused: bool,
        sent: Vec<Vec<f64>>,
    }

    impl SimBackend for Refusing {
        fn name(&self) -> &'static str {
            "refusing"
        }
        fn reset(&mut self, x0: &DVector<f64>) -> Result<Measurement, SimError> {
            self.inner.reset(x0)
        }
        fn step(&mut self, cmd: &Command, dt: f64) -> Result<Measurement, SimError> {
            self.steps += 1;
            if self.steps > self.refuse_from && !self.refused {
                self.refused = true;
                return Err((self.refusal)());
            }
            self.sent.push(cmd.u.as_slice().to_vec());
            self.inner.step(cmd, dt)
        }
    }

    fn speed(u: &[f64]) -> f64 {
        u.iter().fold(0.0_f64, |m, v| m.max(v.abs()))
    }

    #[test]
    fn a_stop_request_brakes_to_rest_and_names_the_signal() {
        let model = panda();
        let mut session = reach(&model);
        let mut sim = KinematicSim::new(model.clone(), 10);
        let stop = StopRequest::new();
        let on_tick_stop = stop.clone();
        let mut seen = 0;
        let out = run_to_end(
            &mut session,
            &mut sim,
            RunOptions {
                stop: Some(stop.clone()),
                ..RunOptions::default()
            },
            &mut |r| {
                seen += 1;
                // mid-reach, the arm moving fast
                if r.t >= 0.3 {
                    on_tick_stop.request(15);
                }
            },
        )
        .expect("run");
        assert_eq!(out.metrics.end_reason, "interrupted: SIGTERM");
        assert!(!out.metrics.success);
        let moving_at_request = out
            .records
            .iter()
            .find(|r| r.t >= 0.3)
            .map(|r| speed(&r.u))
            .unwrap();
        assert!(moving_at_request > 0.1, "{moving_at_request}");
        let last = out.records.last().unwrap();
        assert_eq!(last.mode, ControlMode::Stopped);
        assert_eq!(speed(&last.u), 0.0);
        // the ramp: no control changes faster than its deceleration limit per tick
        let decel =
            ControllerSettings::for_controls(model.base().n_controls(), model.nu()).stop_decel;
        let stopping: Vec<_> = out.records.iter().filter(|r| r.t >= 0.3).collect();
        for w in stopping.windows(2) {
            for (i, (a, b)) in w[0].u.iter().zip(&w[1].u).enumerate() {
                assert!(
                    (a - b).abs() <= decel[i] * 0.01 + 1e-12,
                    "control {i}: {a} -> {b}"
                );
            }
        }
        assert_eq!(
            seen,
            out.records.len(),
            "every braking tick is handed to the host"
        );
        assert!(out.metrics.duration_s < 1.5, "{}", out.metrics.duration_s);
    }

    /// The kinematic robot, reporting its base against a box named 'crate' in steps 5-19.
    struct Bumping {
        inner: KinematicSim,
        steps: usize,
    }

    impl SimBackend for Bumping {
        fn name(&self) -> &'static str {
            "bumping"
        }
        fn reset(&mut self, x0: &DVector<f64>) -> Result<Measurement, SimError> {
            self.inner.reset(x0)
        }
        fn step(&mut self, cmd: &Command, dt: f64) -> Result<Measurement, SimError> {
            self.steps += 1;
            let mut m = self.inner.step(cmd, dt)?;
            if (5..20).contains(&self.steps) {
                m.contacts.push(wbmpc_core::measurement::Contact {
                    robot_link: "base_link".into(),
                    other: "crate/base".into(),
                    normal_force_n: 12.0,
                });
            }
            Ok(m)
        }
    }

    #[test]
    fn a_run_that_finishes_after_an_unintended_contact_fails_and_names_it() {
        let model = panda();
        let mut session = reach(&model);
        let mut sim = Bumping {
            inner: KinematicSim::new(model.clone(), 10),
            steps: 0,
        };
        let out =
            run_to_end(&mut session, &mut sim, RunOptions::default(), &mut |_| {}).expect("run");
        assert_eq!(out.metrics.end_reason, "finished");
        assert_eq!(out.metrics.unintended_contacts, 1);
        assert!(!out.metrics.success);
        let note = out.metrics.diagnostics.join("\n");
        assert!(
            note.contains("the robot touched what no stage allows: base_link against crate/base"),
            "{note}"
        );
        // the same run without the contact succeeds
        let mut session = reach(&model);
        let mut sim = KinematicSim::new(model.clone(), 10);
        let out =
            run_to_end(&mut session, &mut sim, RunOptions::default(), &mut |_| {}).expect("run");
        assert!(out.metrics.success, "{:?}", out.metrics.diagnostics);
    }

    #[test]
    fn a_live_simulators_error_ends_in_the_safe_stop_but_a_dead_ones_does_not() {
        let model = panda();
        for (refusal, braked) in [
            (
                (|| SimError::InvalidState("joint 'panda_joint4' outside its limits".into()))
                    as fn() -> SimError,
                true,
            ),
            (|| SimError::InvalidCommand("x_ref refused".into()), true),
            (
                || SimError::Timeout {
                    deadline_ms: 2000,
                    pid: 1,
                },
                false,
            ),
        ] {
            let mut session = reach(&model);
            let mut sim = Refusing {
                inner: KinematicSim::new(model.clone(), 10),
                steps: 0,
                refuse_from: 30,
                refusal,
                refused: false,
                sent: Vec::new(),
            };
            let out = run_to_end(&mut session, &mut sim, RunOptions::default(), &mut |_| {})
                .expect("run");
            assert!(
                out.metrics.end_reason.starts_with("sim_error"),
                "{}",
                out.metrics.end_reason
            );
            let after: Vec<f64> = sim.sent[30..].iter().map(|u| speed(u)).collect();
            if braked {
                assert!(!after.is_empty(), "{}", refusal());
                assert!(after.windows(2).all(|w| w[1] <= w[0]), "{after:?}");
                assert_eq!(*after.last().unwrap(), 0.0);
                assert_eq!(out.records.last().unwrap().mode, ControlMode::Stopped);
            } else {
                assert!(
                    after.is_empty(),
                    "a dead simulator is not sent anything more"
                );
            }
        }
    }

    #[test]
    fn a_run_without_kept_records_gives_the_same_metrics() {
        let model = panda();
        let run = |keep_records: bool| {
            let mut session = reach(&model);
            let mut sim = KinematicSim::new(model.clone(), 10);
            let mut seen_predictions = 0;
            let out = run_to_end(
                &mut session,
                &mut sim,
                RunOptions {
                    max_duration_s: 1.0,
                    keep_records,
                    ..RunOptions::default()
                },
                &mut |r| seen_predictions += usize::from(!r.predicted_x.is_empty()),
            )
            .expect("run");
            (out, seen_predictions)
        };
        let ((full, seen_full), (lean, seen_lean)) = (run(true), run(false));
        // the host sees every record whole either way
        assert_eq!(seen_full, seen_lean);
        assert_eq!(seen_full, full.records.len());
        assert!(lean.records.is_empty());
        assert_eq!(full.metrics.ticks, full.records.len());
        assert_eq!(lean.metrics.ticks, full.records.len());
        let key = |m: &RunMetrics| {
            let mut v = serde_json::to_value(m).unwrap();
            for timing in [
                "wall_s",
                "realtime_factor",
                "solve_ms",
                "qp_ms",
                "feedback_ms",
                "prepare_ms",
            ] {
                v[timing] = serde_json::Value::Null;
            }
            v
        };
        assert_eq!(key(&full.metrics), key(&lean.metrics));
    }

    #[test]
    fn a_push_on_a_link_the_robot_does_not_have_is_refused_before_the_run() {
        let model = panda();
        let mut session = reach(&model);
        let mut sim = KinematicSim::new(model.clone(), 10);
        let push: Push = "1,base_lnk,0,60,0,0.5".parse().unwrap();
        let err = run_to_end(
            &mut session,
            &mut sim,
            RunOptions {
                pushes: vec![push],
                ..RunOptions::default()
            },
            &mut |_| panic!("no tick may run"),
        )
        .err()
        .expect("refused");
        let msg = err.to_string();
        assert!(
            msg.contains("'base_lnk'") && msg.contains("base_link"),
            "{msg}"
        );
    }
}
