//! `PlanRunner`: the live side of a plan. It owns the current stage, stage start times and the
//! snapshots references need ("hold the EE pose measured at stage start"), checks end conditions
//! once per tick (`update`), and fills the solver's W and references for every knot (`sample`)
//! without allocating and without Rhai. Knots past a predicted stage switch get the next stage.
use crate::error::{Origin, ScriptError, ScriptErrorKind};
use crate::plan::{Condition, EndRule, GripperCommand, OnTimeout, Plan, Reference, Stage};
use nalgebra::{DVector, Isometry3, Vector2};
use std::sync::Arc;
use wbmpc_core::model::world_from_base;
use wbmpc_core::ocp::{HorizonParams, TaskId, TaskKind, TaskReference, TaskSpec};
use wbmpc_core::{GripperState, Measurement};

/// What the runner sees each tick: the robot's measurement and the EE pose derived from it (the
/// host has the robot model; the runner does not). A view: nothing is copied.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    pub measurement: &'a Measurement,
    pub world_from_ee: Isometry3<f64>,
}

impl<'a> Observation<'a> {
    pub fn new(measurement: &'a Measurement, world_from_ee: Isometry3<f64>) -> Self {
        Observation {
            measurement,
            world_from_ee,
        }
    }
}

impl std::ops::Deref for Observation<'_> {
    type Target = Measurement;
    fn deref(&self) -> &Measurement {
        self.measurement
    }
}

/// What happened in one `update`.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum StageEvent {
    StageStarted {
        stage: String,
        index: usize,
        t: f64,
    },
    StageEnded {
        stage: String,
        t: f64,
    },
    Gripper {
        command: GripperCommand,
        t: f64,
    },
    /// a stage's condition did not hold within its timeout
    TimedOut {
        stage: String,
        t: f64,
    },
    /// a stage's `abort_when` held: the behaviour finishes as failed
    Aborted {
        stage: String,
        t: f64,
    },
    /// the last stage ended (`ok`) or a timeout aborted the behaviour (`!ok`); the runner keeps
    /// sampling the last stage so the robot holds
    BehaviourFinished {
        t: f64,
        ok: bool,
    },
    /// a condition could not be evaluated (e.g. a world joint missing from the measured state);
    /// reported once per stage, the condition then counts as false
    ConditionError {
        stage: String,
        message: String,
    },
    /// a new plan took over (its content hash)
    PlanSwapped {
        version: u64,
        t: f64,
    },
}

/// When a new plan replaces the running one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SwapMode {
    /// the current stage runs to its end under the old plan, then the new plan continues after the
    /// stage of the same name (the default; a stage that never ends swaps at once)
    AtStageBoundary,
    /// now: the stage of the same name continues under the new plan with the same start and snapshot
    Immediately,
}

/// The state measured at a stage start (or predicted for a stage that starts inside the horizon).
#[derive(Clone, Debug, PartialEq)]
struct Snapshot {
    t_start: f64,
    ee: Isometry3<f64>,
    /// the EE relative to the base (`base_from_ee`)
    ee_in_base: Isometry3<f64>,
    base: Vector2<f64>,
    heading: f64,
    posture: DVector<f64>,
}

impl Snapshot {
    fn new(n_arm: usize) -> Self {
        Snapshot {
            t_start: 0.0,
            ee: Isometry3::identity(),
            ee_in_base: Isometry3::identity(),
            base: Vector2::zeros(),
            heading: 0.0,
            posture: DVector::zeros(n_arm),
        }
    }
    fn measure(&mut self, t_start: f64, obs: &Observation) {
        self.t_start = t_start;
        self.ee = obs.world_from_ee;
        let x = &obs.x;
        let get = |i: usize| x.get(i).copied().unwrap_or(0.0);
        self.base = Vector2::new(get(0), get(1));
        self.heading = get(2);
        for (i, q) in self.posture.iter_mut().enumerate() {
            *q = get(3 + i);
        }
        self.ee_in_base = self.world_from_base().inverse() * self.ee;
    }
    fn world_from_base(&self) -> Isometry3<f64> {
        world_from_base(self.base.x, self.base.y, self.heading)
    }
    fn copy_from(&mut self, other: &Snapshot) {
        self.t_start = other.t_start;
        self.ee = other.ee;
        self.ee_in_base = other.ee_in_base;
        self.base = other.base;
        self.heading = other.heading;
        self.posture.copy_from(&other.posture);
    }
}

/// A plan and how its tasks map onto the controller's task layout.
#[derive(Clone, Debug)]
struct Active {
    plan: Arc<Plan>,
    /// layout index -> plan task index
    from_layout: Vec<Option<usize>>,
}

/// One entry of the upcoming stage timeline inside the horizon.
#[derive(Clone, Copy, Debug)]
struct Upcoming {
    pending: bool,
    stage: usize,
    start: f64,
}

/// The task layout or horizon size does not match what the runner was built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "horizon parameters hold {got_tasks} tasks, the plan's controller layout has {expected_tasks}"
)]
pub struct ShapeMismatch {
    pub expected_tasks: usize,
    pub got_tasks: usize,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    NotStarted,
    Running,
    Finished { ok: bool },
}

/// Runs a plan: stage bookkeeping per tick and sampling per horizon.
#[derive(Debug)]
pub struct PlanRunner {
    layout: Vec<TaskSpec>,
    active: Active,
    pending: Option<Active>,
    stage: usize,
    phase: Phase,
    snaps: Vec<Snapshot>,
    /// scratch: snapshot predicted for timeline[j] (j = 0 holds the measurement now)
    pred: Vec<Snapshot>,
    timeline: Vec<Upcoming>,
    cond_error_reported: bool,
    queued: Vec<StageEvent>,
    last_obs: Snapshot,
    n_arm: usize,
    /// dry run: every condition counts as true once it may be checked
    assume_conditions: bool,
}

const MAX_PREVIEW: usize = 32;

impl PlanRunner {
    /// A runner whose controller layout is `plan.tasks()`.
    pub fn new(plan: Arc<Plan>) -> Self {
        let layout = plan.tasks().to_vec();
        let n_arm = plan.n_arm();
        let from_layout = (0..layout.len()).map(Some).collect();
        let n_stages = plan.stages().len();
        PlanRunner {
            layout,
            active: Active { plan, from_layout },
            pending: None,
            stage: 0,
            phase: Phase::NotStarted,
            snaps: (0..n_stages).map(|_| Snapshot::new(n_arm)).collect(),
            pred: (0..MAX_PREVIEW).map(|_| Snapshot::new(n_arm)).collect(),
            timeline: Vec::with_capacity(MAX_PREVIEW),
            cond_error_reported: false,
            queued: Vec::new(),
            last_obs: Snapshot::new(n_arm),
            n_arm,
            assume_conditions: false,
        }
    }

    /// For dry runs (`wbmpc check`): treat every end / start condition as holding as soon as it may
    /// and the stage's tracks have reached their ends (a robot that follows them exactly).
    pub fn assume_conditions_hold(&mut self, yes: bool) {
        self.assume_conditions = yes;
    }

    /// The task layout the controller was built for (the first plan's tasks).
    pub fn tasks(&self) -> &[TaskSpec] {
        &self.layout
    }
    pub fn plan(&self) -> &Arc<Plan> {
        &self.active.plan
    }
    /// Whether a swap waits for the current stage's end.
    pub fn has_pending_swap(&self) -> bool {
        self.pending.is_some()
    }
    /// The content hash of the plan waiting for the current stage's end, if any.
    pub fn pending_version(&self) -> Option<u64> {
        self.pending.as_ref().map(|p| p.plan.version())
    }
    /// The current stage's index and name.
    pub fn current_stage(&self) -> (usize, &str) {
        (self.stage, &self.active.plan.stages()[self.stage].name)
    }
    /// World obstacles the current stage lets the robot touch (collision constraints leave them out).
    pub fn allowed_contacts(&self) -> &[String] {
        &self.active.plan.stages()[self.stage].allow_contact
    }
    /// When the current stage started (run time, s), once started.
    pub fn stage_start(&self) -> Option<f64> {
        (self.phase != Phase::NotStarted).then(|| self.snaps[self.stage].t_start)
    }
    /// None while running, Some(ok) once the behaviour finished.
    pub fn finished(&self) -> Option<bool> {
        match self.phase {
            Phase::Finished { ok } => Some(ok),
            _ => None,
        }
    }

    /// `HorizonParams` for the layout with `n_knots` = N + 1 knots and references of the right shapes.
    pub fn new_params(&self, n_knots: usize) -> HorizonParams {
        let plan = &self.active.plan;
        HorizonParams::new(&self.layout, n_knots, |t| plan.placeholder_reference(t))
    }

    /// Replace the plan (hot reload). The new plan's tasks must be among the controller's (same
    /// name, kind and Q); otherwise the running plan stays and the error says why.
    pub fn swap(&mut self, new_plan: Arc<Plan>, mode: SwapMode) -> Result<(), ScriptError> {
        let mut from_layout = vec![None; self.layout.len()];
        for (i, t) in new_plan.tasks().iter().enumerate() {
            let origin = new_plan
                .files()
                .first()
                .map(|f| Origin::new(f, 0, 0))
                .unwrap_or_else(|| Origin::new("<plan>", 0, 0));
            let Some(j) = self.layout.iter().position(|l| l.name == t.name) else {
                let names: Vec<&str> = self.layout.iter().map(|l| l.name.as_str()).collect();
                return Err(ScriptError::new(
                    ScriptErrorKind::Swap,
                    origin,
                    format!("the edited behaviour adds task '{}'; the running controller has {}: restart the run to add tasks", t.name, names.join(", ")),
                ));
            };
            if self.layout[j].kind != t.kind || self.layout[j].q_diag != t.q_diag {
                return Err(ScriptError::new(
                    ScriptErrorKind::Swap,
                    origin,
                    format!("the edited behaviour changes the kind or Q of task '{}': restart the run to change them", t.name),
                ));
            }
            from_layout[j] = Some(i);
        }
        let next = Active {
            plan: new_plan,
            from_layout,
        };
        // a stage that never ends has no boundary to wait for
        let endless = matches!(self.active.plan.stages()[self.stage].end, EndRule::Never);
        match (mode, self.phase) {
            (SwapMode::AtStageBoundary, Phase::Running) if !endless => self.pending = Some(next),
            (_, Phase::Running) | (_, Phase::Finished { .. }) => {
                let name = self.active.plan.stages()[self.stage].name.clone();
                let t = self.last_obs.t_start;
                let version = next.plan.version();
                match next.plan.stage_index(&name) {
                    Some(idx) => {
                        let snap = self.snaps[self.stage].clone();
                        self.install(next, idx, &snap);
                    }
                    None => {
                        let snap = self.last_obs.clone();
                        self.install(next, 0, &snap);
                        self.queued.push(StageEvent::StageStarted {
                            stage: self.active.plan.stages()[0].name.clone(),
                            index: 0,
                            t,
                        });
                    }
                }
                self.phase = Phase::Running;
                self.queued.push(StageEvent::PlanSwapped { version, t });
            }
            (_, Phase::NotStarted) => {
                let n = next.plan.stages().len();
                self.active = next;
                self.snaps = (0..n).map(|_| Snapshot::new(self.n_arm)).collect();
            }
        }
        Ok(())
    }

    /// Make `next` active at stage `idx`, whose snapshot is `snap`; earlier snapshots carry over by
    /// stage name (for `previous()` anchors), others take `snap`.
    fn install(&mut self, next: Active, idx: usize, snap: &Snapshot) {
        let old = &self.active.plan;
        let snaps: Vec<Snapshot> = next
            .plan
            .stages()
            .iter()
            .enumerate()
            .map(|(i, st)| {
                if i == idx {
                    return snap.clone();
                }
                match old.stage_index(&st.name) {
                    Some(j) if i < idx && j < self.snaps.len() => self.snaps[j].clone(),
                    _ => snap.clone(),
                }
            })
            .collect();
        self.snaps = snaps;
        self.active = next;
        self.stage = idx;
        self.cond_error_reported = false;
    }

    /// Once per tick: start the behaviour, end stages whose time or condition has come, fire events.
    pub fn update(&mut self, obs: &Observation) -> Vec<StageEvent> {
        let mut events = std::mem::take(&mut self.queued);
        self.last_obs.measure(obs.t, obs);
        if self.phase == Phase::NotStarted {
            self.phase = Phase::Running;
            self.stage = 0;
            self.snaps[0].measure(obs.t, obs);
            self.start_events(0, obs.t, &mut events);
        }
        // a few switches per tick at most (stages last > 0 s); the bound guards against a bug looping
        for _ in 0..8 {
            if self.phase != Phase::Running {
                break;
            }
            let stage = &self.active.plan.stages()[self.stage];
            let start = self.snaps[self.stage].t_start;
            let elapsed = obs.t - start;
            // a dry run (a robot that follows its references exactly) never aborts
            let abort = match &stage.abort_when {
                Some(c) if !self.assume_conditions => {
                    let at = (obs, stage, &self.snaps[..], elapsed);
                    holds_or_report(c, at, &mut self.cond_error_reported, &mut events)
                }
                _ => false,
            };
            if abort {
                events.push(StageEvent::Aborted {
                    stage: stage.name.clone(),
                    t: obs.t,
                });
                finish_failed(&stage.name, obs.t, &mut events);
                self.phase = Phase::Finished { ok: false };
                break;
            }
            let next_start = match &stage.end {
                EndRule::Never => None,
                EndRule::After(d) => (obs.t > start + d).then_some(start + d),
                EndRule::When {
                    condition,
                    earliest,
                    timeout,
                    on_timeout,
                } => {
                    let holds = if elapsed >= *earliest && self.assume_conditions {
                        // a robot that follows its references exactly: done when the tracks are
                        // (or at its timeout, the latest it may end)
                        let since = |a: usize| obs.t - self.snaps[a].t_start;
                        elapsed + 1e-9 >= *timeout
                            || stage
                                .tasks
                                .iter()
                                .all(|st| since(st.anchor) + 1e-9 >= st.reference.duration())
                    } else if elapsed >= *earliest {
                        let at = (obs, stage, &self.snaps[..], elapsed);
                        holds_or_report(condition, at, &mut self.cond_error_reported, &mut events)
                    } else {
                        false
                    };
                    if holds {
                        Some(obs.t)
                    } else if elapsed > *timeout {
                        events.push(StageEvent::TimedOut {
                            stage: stage.name.clone(),
                            t: obs.t,
                        });
                        if *on_timeout == OnTimeout::Abort {
                            finish_failed(&stage.name, obs.t, &mut events);
                            self.phase = Phase::Finished { ok: false };
                            break;
                        }
                        Some(obs.t)
                    } else {
                        None
                    }
                }
            };
            let Some(t_switch) = next_start else { break };
            events.push(StageEvent::StageEnded {
                stage: stage.name.clone(),
                t: t_switch,
            });
            for c in &stage.on_end {
                events.push(StageEvent::Gripper {
                    command: *c,
                    t: t_switch,
                });
            }
            let name = stage.name.clone();
            let cur = self.stage;
            if let Some(next) = self.pending.take() {
                let version = next.plan.version();
                let idx = next
                    .plan
                    .stage_index(&name)
                    .map(|i| i + 1)
                    .unwrap_or(cur + 1);
                let mut snap = Snapshot::new(self.n_arm);
                snap.measure(t_switch, obs);
                if idx >= next.plan.stages().len() {
                    let last = next.plan.stages().len() - 1;
                    self.install(next, last, &snap);
                    events.push(StageEvent::PlanSwapped {
                        version,
                        t: t_switch,
                    });
                    events.push(StageEvent::BehaviourFinished {
                        t: t_switch,
                        ok: true,
                    });
                    self.phase = Phase::Finished { ok: true };
                    break;
                }
                self.install(next, idx, &snap);
                events.push(StageEvent::PlanSwapped {
                    version,
                    t: t_switch,
                });
                self.start_events(idx, t_switch, &mut events);
            } else if cur + 1 < self.active.plan.stages().len() {
                self.stage = cur + 1;
                self.snaps[cur + 1].measure(t_switch, obs);
                self.cond_error_reported = false;
                self.start_events(cur + 1, t_switch, &mut events);
            } else {
                events.push(StageEvent::BehaviourFinished {
                    t: t_switch,
                    ok: true,
                });
                self.phase = Phase::Finished { ok: true };
            }
        }
        events
    }

    fn start_events(&self, idx: usize, t: f64, events: &mut Vec<StageEvent>) {
        let stage = &self.active.plan.stages()[idx];
        events.push(StageEvent::StageStarted {
            stage: stage.name.clone(),
            index: idx,
            t,
        });
        for c in &stage.on_start {
            events.push(StageEvent::Gripper { command: *c, t });
        }
    }

    /// Fill W[i, k] and refs[i][k] for knots k = 0..N at times t + k dt. A stage switch predicted at
    /// t_s gives the next stage to knots k > (t_s - t) / dt. No allocation, no script.
    pub fn sample(
        &mut self,
        t: f64,
        dt: f64,
        obs: &Observation,
        params: &mut HorizonParams,
    ) -> Result<(), ShapeMismatch> {
        if params.weights.n_tasks() != self.layout.len() || params.refs.len() != self.layout.len() {
            return Err(ShapeMismatch {
                expected_tasks: self.layout.len(),
                got_tasks: params.weights.n_tasks(),
            });
        }
        let n_knots = params.n_knots();
        let horizon_end = t + dt * (n_knots.saturating_sub(1)) as f64;
        // the measurement now, and the current stage (virtually started now before the first update)
        self.pred[0].measure(t, obs);
        let (cur_stage, cur_start) = match self.phase {
            Phase::NotStarted => (0, t),
            _ => (self.stage, self.snaps[self.stage].t_start),
        };
        if self.phase == Phase::NotStarted {
            self.snaps[0].copy_from(&self.pred[0]);
        }
        self.timeline.clear();
        self.timeline.push(Upcoming {
            pending: false,
            stage: cur_stage,
            start: cur_start,
        });
        if !matches!(self.phase, Phase::Finished { .. }) {
            while self.timeline.len() < MAX_PREVIEW {
                let last = *self.timeline.last().expect("non-empty");
                let plan = self.plan_of(last.pending);
                let EndRule::After(d) = plan.stages()[last.stage].end else {
                    break;
                };
                let end = last.start + d;
                if end >= horizon_end {
                    break;
                }
                let next = if !last.pending {
                    if let Some(p) = &self.pending {
                        let name = &plan.stages()[last.stage].name;
                        let idx = p
                            .plan
                            .stage_index(name)
                            .map(|i| i + 1)
                            .unwrap_or(last.stage + 1);
                        (idx < p.plan.stages().len()).then_some(Upcoming {
                            pending: true,
                            stage: idx,
                            start: end,
                        })
                    } else {
                        (last.stage + 1 < plan.stages().len()).then_some(Upcoming {
                            pending: false,
                            stage: last.stage + 1,
                            start: end,
                        })
                    }
                } else {
                    (last.stage + 1 < plan.stages().len()).then_some(Upcoming {
                        pending: true,
                        stage: last.stage + 1,
                        start: end,
                    })
                };
                let Some(next) = next else { break };
                self.timeline.push(next);
            }
        }
        // predicted snapshots of the upcoming stages: the previous stage's reference at the switch
        // where it has one, else what is measured now
        for j in 1..self.timeline.len() {
            let prev = self.timeline[j - 1];
            let at = self.timeline[j].start;
            let (head, tail) = self.pred.split_at_mut(j);
            let target = &mut tail[0];
            // what the previous stage does not steer stays as predicted (or measured, for the current one)
            target.copy_from(&head[j - 1]);
            target.t_start = at;
            let plan = if prev.pending {
                &self.pending.as_ref().expect("pending in timeline").plan
            } else {
                &self.active.plan
            };
            let stage = &plan.stages()[prev.stage];
            // which EE value the stage steers (the other follows from it and the base at the end)
            let (mut ee_world, mut ee_base) = (false, false);
            for st in &stage.tasks {
                if st.weight.at(at - self.timeline[j - 1].start) <= 0.0 {
                    continue;
                }
                let anchor = anchor_snapshot(
                    &self.timeline[..j],
                    head,
                    &self.snaps,
                    prev.pending,
                    st.anchor,
                );
                let s = at - anchor.t_start;
                match (&st.reference, plan.tasks()[st.task.0].kind) {
                    (Reference::Pose(tr), TaskKind::EePose { .. }) => {
                        target.ee = tr.at(s, &anchor.ee);
                        ee_world = true;
                    }
                    (Reference::Pose(tr), TaskKind::EePosition) => {
                        target.ee.translation = tr.at(s, &anchor.ee).translation;
                        ee_world = true;
                    }
                    (Reference::PoseInBase(tr), TaskKind::EePose { .. }) => {
                        target.ee_in_base = tr.at(s, &anchor.ee_in_base);
                        ee_base = true;
                    }
                    (Reference::PoseInBase(tr), TaskKind::EePosition) => {
                        target.ee_in_base.translation = tr.at(s, &anchor.ee_in_base).translation;
                        ee_base = true;
                    }
                    (Reference::Position2(tr), _) => target.base = tr.at(s, &anchor.base),
                    (Reference::Heading(tr), _) => target.heading = tr.at(s, &anchor.heading),
                    (Reference::Posture(tr), _) => {
                        tr.write_at(s, &anchor.posture, &mut target.posture)
                    }
                    _ => {}
                }
            }
            if ee_base && !ee_world {
                target.ee = target.world_from_base() * target.ee_in_base;
            } else {
                target.ee_in_base = target.world_from_base().inverse() * target.ee;
            }
        }
        // the knots
        let mut seg = 0;
        for k in 0..n_knots {
            let tau = t + dt * k as f64;
            while seg + 1 < self.timeline.len()
                && (k as f64) > (self.timeline[seg + 1].start - t) / dt
            {
                seg += 1;
            }
            let up = self.timeline[seg];
            let active = if up.pending {
                self.pending.as_ref().expect("pending in timeline")
            } else {
                &self.active
            };
            let plan = &active.plan;
            let stage = &plan.stages()[up.stage];
            params.manipulability_weight[k] = stage.manipulability_weight;
            if k == 0 {
                params.reject_disturbances = stage.reject_disturbances;
            }
            for (li, spec) in self.layout.iter().enumerate() {
                let entry = active.from_layout[li].and_then(|pi| stage.task(TaskId(pi)));
                let slot = &mut params.refs[li][k];
                match entry {
                    Some(st) => {
                        params
                            .weights
                            .set(TaskId(li), k, st.weight.at(tau - up.start));
                        let anchor = if seg == 0 {
                            anchor_snapshot(
                                &self.timeline[..1],
                                &self.pred[..1],
                                &self.snaps,
                                up.pending,
                                st.anchor,
                            )
                        } else {
                            anchor_snapshot(
                                &self.timeline[..=seg],
                                &self.pred[..=seg],
                                &self.snaps,
                                up.pending,
                                st.anchor,
                            )
                        };
                        write_reference(slot, &st.reference, tau - anchor.t_start, anchor);
                    }
                    None => {
                        params.weights.set(TaskId(li), k, 0.0);
                        write_measured(slot, &spec.kind, &self.pred[0]);
                    }
                }
            }
        }
        Ok(())
    }

    fn plan_of(&self, pending: bool) -> &Plan {
        if pending {
            &self.pending.as_ref().expect("pending in timeline").plan
        } else {
            &self.active.plan
        }
    }
}

/// The snapshot a reference anchored at `anchor` (a stage index in the plan of the entry) uses:
/// the latest matching upcoming entry's prediction, else the actual snapshot of the running plan.
fn anchor_snapshot<'a>(
    timeline: &[Upcoming],
    pred: &'a [Snapshot],
    snaps: &'a [Snapshot],
    pending: bool,
    anchor: usize,
) -> &'a Snapshot {
    for j in (1..timeline.len()).rev() {
        if timeline[j].pending == pending && timeline[j].stage == anchor {
            return &pred[j];
        }
    }
    if !pending {
        if let Some(s) = snaps.get(anchor) {
            return s;
        }
    }
    // an anchor of the pending plan not previewed (carried over at the swap): use the latest prediction
    &pred[timeline.len().saturating_sub(1).min(pred.len() - 1)]
}

fn write_reference(slot: &mut TaskReference, r: &Reference, s: f64, snap: &Snapshot) {
    match r {
        Reference::Pose(tr) => *slot = TaskReference::Pose(tr.at(s, &snap.ee)),
        Reference::PoseInBase(tr) => *slot = TaskReference::PoseInBase(tr.at(s, &snap.ee_in_base)),
        Reference::Position2(tr) => *slot = TaskReference::Position2(tr.at(s, &snap.base)),
        Reference::Heading(tr) => *slot = TaskReference::Heading(tr.at(s, &snap.heading)),
        Reference::Velocity(v) => write_vector(slot, v, true),
        Reference::Posture(tr) => {
            if !matches!(slot, TaskReference::Posture(d) if d.len() == snap.posture.len()) {
                // only when the params were not made by `new_params` (allocates once, then reuses)
                *slot = TaskReference::Posture(snap.posture.clone());
            }
            if let TaskReference::Posture(d) = slot {
                tr.write_at(s, &snap.posture, d);
            }
        }
    }
}

fn write_vector(slot: &mut TaskReference, v: &DVector<f64>, velocity: bool) {
    match slot {
        TaskReference::Velocity(d) if velocity && d.len() == v.len() => d.copy_from(v),
        TaskReference::Posture(d) if !velocity && d.len() == v.len() => d.copy_from(v),
        // only when the params were not made by `new_params` (allocates once, then reuses)
        _ => {
            *slot = if velocity {
                TaskReference::Velocity(v.clone())
            } else {
                TaskReference::Posture(v.clone())
            }
        }
    }
}

/// A disabled task (weight 0) still gets a finite reference: what is measured now.
fn write_measured(slot: &mut TaskReference, kind: &TaskKind, now: &Snapshot) {
    match kind {
        TaskKind::EePose { .. } | TaskKind::EePosition => *slot = TaskReference::Pose(now.ee),
        TaskKind::BasePosition => *slot = TaskReference::Position2(now.base),
        TaskKind::BaseHeading => *slot = TaskReference::Heading(now.heading),
        TaskKind::WheelVelocity => {
            if let TaskReference::Velocity(d) = slot {
                d.fill(0.0);
            }
        }
        TaskKind::Posture => {
            if let TaskReference::Posture(d) = slot {
                if d.len() == now.posture.len() {
                    d.copy_from(&now.posture);
                }
            }
        }
    }
}

fn eval(
    c: &Condition,
    obs: &Observation,
    stage: &Stage,
    snaps: &[Snapshot],
    elapsed: f64,
) -> Result<bool, String> {
    Ok(match c {
        Condition::EeError {
            position_m,
            rotation_rad,
            task,
            moving,
        } => {
            let Some(st) = stage.task(*task) else {
                return Err("the stage has no EE task".into());
            };
            let anchor = &snaps[st.anchor];
            // the reference and the measured EE, both in the world or both relative to the base
            let (tr, start, ee) = match &st.reference {
                Reference::Pose(tr) => (tr, &anchor.ee, obs.world_from_ee),
                Reference::PoseInBase(tr) => {
                    let x = &obs.x;
                    let get = |i: usize| x.get(i).copied().unwrap_or(0.0);
                    let base = world_from_base(get(0), get(1), get(2));
                    (tr, &anchor.ee_in_base, base.inverse() * obs.world_from_ee)
                }
                _ => return Err("the EE task has no pose reference".into()),
            };
            let s = if *moving {
                obs.t - anchor.t_start
            } else {
                tr.duration()
            };
            let reference = tr.at(s, start);
            let dp = (ee.translation.vector - reference.translation.vector).norm();
            let dr = (reference.rotation.inverse() * ee.rotation).angle();
            dp < *position_m && (rotation_rad.is_infinite() || dr < *rotation_rad)
        }
        Condition::BaseError { m, task } => {
            let Some(st) = stage.task(*task) else {
                return Err("the stage has no base task".into());
            };
            let Reference::Position2(tr) = &st.reference else {
                return Err("the base task has no position reference".into());
            };
            let anchor = &snaps[st.anchor];
            let reference = tr.at(tr.duration(), &anchor.base);
            (base_of(obs) - reference).norm() < *m
        }
        Condition::TrackDone => stage.tasks.iter().all(|st| {
            let since = obs.t - snaps[st.anchor].t_start;
            since + 1e-9 >= st.reference.duration()
        }),
        Condition::WorldJointAbove { joint, value } => world_joint(obs, joint)? > *value,
        Condition::WorldJointBelow { joint, value } => world_joint(obs, joint)? < *value,
        Condition::BaseNear { point, tolerance_m } => (base_of(obs) - point).norm() < *tolerance_m,
        Condition::BaseBeyond { point, normal } => (base_of(obs) - point).dot(normal) > 0.0,
        Condition::Grasped => obs.grasped,
        Condition::Released => !obs.grasped && obs.gripper == GripperState::Open,
        Condition::Gripper(state) => obs.gripper == *state,
        Condition::Contact(a, b) => obs.contacts.iter().any(|c| {
            let (x, y) = (&c.robot_link, &c.other);
            (x == a && y == b) || (x == b && y == a)
        }),
        Condition::Elapsed(s) => elapsed >= *s,
        Condition::All(cs) => {
            for c in cs {
                if !eval(c, obs, stage, snaps, elapsed)? {
                    return Ok(false);
                }
            }
            true
        }
        Condition::Any(cs) => {
            for c in cs {
                if eval(c, obs, stage, snaps, elapsed)? {
                    return Ok(true);
                }
            }
            false
        }
        Condition::Not(c) => !eval(c, obs, stage, snaps, elapsed)?,
    })
}

fn base_of(obs: &Observation) -> Vector2<f64> {
    Vector2::new(
        obs.x.get(0).copied().unwrap_or(0.0),
        obs.x.get(1).copied().unwrap_or(0.0),
    )
}

fn world_joint(obs: &Observation, name: &str) -> Result<f64, String> {
    obs.world_joints
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, v)| *v)
        .ok_or_else(|| format!("world joint '{name}' is not in the measured state"))
}

/// Whether `condition` holds at (observation, stage, stage snapshots, seconds into the stage); one
/// that cannot be evaluated counts as false and is reported once per stage (`reported`).
fn holds_or_report(
    condition: &Condition,
    (obs, stage, snaps, elapsed): (&Observation, &Stage, &[Snapshot], f64),
    reported: &mut bool,
    events: &mut Vec<StageEvent>,
) -> bool {
    eval(condition, obs, stage, snaps, elapsed).unwrap_or_else(|message| {
        if !*reported {
            *reported = true;
            events.push(StageEvent::ConditionError {
                stage: stage.name.clone(),
                message,
            });
        }
        false
    })
}

/// The events of a behaviour that fails in `stage` at `t`: the stage ends, the behaviour finishes.
fn finish_failed(stage: &str, t: f64, events: &mut Vec<StageEvent>) {
    events.push(StageEvent::StageEnded {
        stage: stage.to_string(),
        t,
    });
    events.push(StageEvent::BehaviourFinished { t, ok: false });
}
