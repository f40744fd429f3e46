//! `metrics.json` of a run, summarised from its tick records. Scripts and CI read these keys: keep them
//! stable. Also the timing statistics (median / p95 / p99 / max) the benchmarks report.
use crate::tick_record::TickRecord;
use serde::Serialize;
use wbmpc_core::model::RobotModel;
use wbmpc_core::qp::QpStatus;
use wbmpc_core::solver::ControlMode;

#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Summary {
    pub median: f64,
    pub p95: f64,
    pub p99: f64,
    pub max: f64,
    pub mean: f64,
}

/// Percentiles by nearest rank on a sorted copy. Empty input gives NaNs.
pub fn summarize(samples: &[f64]) -> Summary {
    if samples.is_empty() {
        return Summary {
            median: f64::NAN,
            p95: f64::NAN,
            p99: f64::NAN,
            max: f64::NAN,
            mean: f64::NAN,
        };
    }
    let mut s = samples.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let pick = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
    let median = if s.len() % 2 == 1 {
        s[s.len() / 2]
    } else {
        0.5 * (s[s.len() / 2 - 1] + s[s.len() / 2])
    };
    Summary {
        median,
        p95: pick(0.95),
        p99: pick(0.99),
        max: s[s.len() - 1],
        mean: s.iter().sum::<f64>() / s.len() as f64,
    }
}

/// A stage of a run, from its first tick to the first tick of the next stage (or the end), s.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct StageSpan {
    pub name: String,
    pub start_s: f64,
    pub end_s: f64,
}

/// Max, RMS and final of an error over a stretch of ticks, m.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MaxRmsFinal {
    pub max: f64,
    pub rms: f64,
    pub r#final: f64,
}

/// One stage of a run in `metrics.json`: its span and how well its EE and base references were
/// followed (keys present only where the stage has such a reference).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageMetrics {
    pub name: String,
    pub start_s: f64,
    pub end_s: f64,
    pub duration_s: f64,
    /// EE position against its reference at knot 0, m
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ee_position_error_m: Option<MaxRmsFinal>,
    /// base (x, y) against its reference at knot 0, m
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base_position_error_m: Option<MaxRmsFinal>,
}

#[derive(Clone, Debug, Serialize)]
pub struct MaxFinal {
    pub max: f64,
    pub r#final: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct MinMeanFinal {
    pub min: f64,
    pub mean: f64,
    pub r#final: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct SolveMs {
    pub median: f64,
    pub p95: f64,
    pub max: f64,
}

impl From<Summary> for SolveMs {
    fn from(s: Summary) -> Self {
        SolveMs {
            median: s.median,
            p95: s.p95,
            max: s.max,
        }
    }
}

/// Median, p99 and max of the QP iterations per tick.
#[derive(Clone, Debug, Serialize)]
pub struct QpIterations {
    pub median: f64,
    pub p99: f64,
    pub max: f64,
}

impl QpIterations {
    /// Of the iteration counts of the ticks that solved a QP.
    pub fn of(iterations: &[f64]) -> Self {
        let s = summarize(iterations);
        QpIterations {
            median: s.median,
            p99: s.p99,
            max: s.max,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct RunMetrics {
    pub behaviour: String,
    pub controller: String,
    pub sim: String,
    pub world: String,
    pub success: bool,
    /// why the run ended: "finished", "aborted" (a stage timed out with on_timeout "abort"),
    /// "time_limit", "safe_stop", "sim_error: ...", "interrupted: ..." (as `RunFacts::end_reason`)
    pub end_reason: String,
    pub duration_s: f64,
    pub ticks: usize,
    pub stages: Vec<StageMetrics>,
    pub solve_ms: SolveMs,
    /// QP iterations per tick over the ticks that solved a QP
    pub qp_iterations: QpIterations,
    /// ticks whose QP ran out of its budget (`SessionSettings::qp_max_iterations`) at an iterate good
    /// enough to apply (status `budget_limited`)
    pub qp_budget_limited_ticks: usize,
    /// ticks whose QP ran out of its budget at an iterate not good enough (status `max_iterations` or
    /// `max_time`): the controller held its plan (these count in `solver_failures` too)
    pub qp_budget_held_ticks: usize,
    /// ticks whose controller did not track a fresh answer (a failed solve or linearisation, a
    /// refused state: it held its plan, braked or stood after a safe stop of its own); the run's
    /// safe stop after a signal or a simulator fault is not counted
    pub solver_failures: usize,
    pub ee_position_error_m: MaxFinal,
    pub manipulability: MinMeanFinal,
    pub base_speed_max_mps: f64,
    /// smallest signed distance between the robot's collision shapes and the obstacles the
    /// constraints saw, or between two of its self-checked shapes (3-D), m
    pub collision_clearance_min_m: f64,
    /// the pair at `collision_clearance_min_m` (its first tick) and its margin, e.g.
    /// "panda_link2[0] and the robot's own panda_link4[0], margin 0 m"
    pub collision_clearance_min_pair: String,
    /// contact events (robot against the world or itself, reported by the simulator) that no stage
    /// allows (`contacts::ContactTracker`); 0 in a simulator without contacts
    pub unintended_contacts: usize,
    /// those contacts per (link, other, stage)
    pub unintended_contact_spans: Vec<crate::door::ContactSpan>,
    pub joint_limit_violation_max: f64,
    /// ticks at which some arm joint's commanded velocity has a second difference
    /// |u[t+1] - 2 u[t] + u[t-1]| above 0.5 rad/s (`run::arm_command_chatter_ticks`): a few at stage
    /// switches, one per tick when the plan flips between two branches
    pub arm_command_chatter_ticks: usize,
    /// ticks at which some base control (a wheel speed of a diff-drive base; vx, vy, omega of an omni
    /// base) is commanded within 1 % of its limit (`run::base_limit_ticks`)
    pub base_limit_ticks: usize,
    pub realtime_factor: f64,
    pub plan_versions: Vec<String>,
    pub diagnostics: Vec<String>,
    /// door success criteria and timeline, in worlds with a door
    #[serde(skip_serializing_if = "Option::is_none")]
    pub door: Option<crate::door::DoorMetrics>,
    /// what the run recorded: {"mcap": counts and path, "video": frames and path}
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<serde_json::Value>,
    /// a seeded run (`--seed`): the seed, the offsets drawn from the world's `[perturb]` table and
    /// the values the run used
    #[serde(skip_serializing_if = "Option::is_none")]
    pub perturbation: Option<wbmpc_core::world::Perturbation>,
    /// behaviour constants replaced for this run (`--set NAME=VALUE`), as given
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub constants: std::collections::BTreeMap<String, String>,
}

/// What a run was, for the head of its metrics: names, outcome, times.
#[derive(Clone, Debug, Default)]
pub struct RunFacts {
    pub behaviour: String,
    pub controller: String,
    pub sim: String,
    pub world: String,
    pub success: bool,
    /// why the run ended: "finished", "aborted" (a stage timed out with on_timeout "abort"),
    /// "time_limit", "safe_stop", "sim_error: ...", "interrupted: ..."
    pub end_reason: String,
    /// sim time at the end, s
    pub duration_s: f64,
    /// wall-clock time the run took, s
    pub wall_s: f64,
    pub diagnostics: Vec<String>,
}

/// Max, sum of squares, count and last value of an error, gathered tick by tick.
#[derive(Clone, Debug, Default)]
struct ErrorTally {
    max: f64,
    sum_sq: f64,
    n: usize,
    last: f64,
}

impl ErrorTally {
    fn add(&mut self, e: f64) {
        self.max = self.max.max(e);
        self.sum_sq += e * e;
        self.n += 1;
        self.last = e;
    }
    /// None for no samples.
    fn finish(&self) -> Option<MaxRmsFinal> {
        (self.n > 0).then(|| MaxRmsFinal {
            max: self.max,
            rms: (self.sum_sq / self.n as f64).sqrt(),
            r#final: self.last,
        })
    }
}

/// One stage's span and errors so far.
#[derive(Clone, Debug)]
struct StageTally {
    span: StageSpan,
    ee: ErrorTally,
    base: ErrorTally,
}

/// The figures of `metrics.json` gathered tick by tick: `observe` every record as it is made (in time
/// order), `finish` at the end. It keeps the stages and one solve time and QP iteration count per tick (16 bytes; the
/// percentiles need them), never the records, so an hour-long run costs a few MB.
/// A stage starts at the first record with its name and ends at the next stage's first record (or the
/// end of the run); its errors are those of its own records.
#[derive(Clone, Debug)]
pub struct RunTally {
    n_base_u: usize,
    base_control_max: Vec<f64>,
    joint_limits: Vec<(f64, f64)>,
    ticks: usize,
    not_tracking: usize,
    solve_ms: Vec<f64>,
    /// QP iterations of the ticks that solved a QP
    qp_iterations: Vec<f64>,
    qp_budget_limited: usize,
    qp_budget_held: usize,
    ee: ErrorTally,
    manip_min: f64,
    manip_sum: f64,
    manip_last: f64,
    joint_limit_violation: f64,
    base_speed_max: f64,
    clearance_min: f64,
    clearance_min_pair: String,
    chatter: usize,
    /// the commanded controls of the two ticks before the last one observed (for the chatter)
    previous_u: [Vec<f64>; 2],
    base_limit: usize,
    stages: Vec<StageTally>,
}

impl RunTally {
    pub fn new(model: &RobotModel) -> Self {
        RunTally {
            n_base_u: model.base().n_controls(),
            base_control_max: model.base_control_max().to_vec(),
            joint_limits: model
                .arm_joints()
                .iter()
                .map(|j| (j.lower, j.upper))
                .collect(),
            ticks: 0,
            not_tracking: 0,
            solve_ms: Vec::new(),
            qp_iterations: Vec::new(),
            qp_budget_limited: 0,
            qp_budget_held: 0,
            ee: ErrorTally::default(),
            manip_min: f64::INFINITY,
            manip_sum: 0.0,
            manip_last: f64::NAN,
            joint_limit_violation: 0.0,
            base_speed_max: 0.0,
            clearance_min: f64::INFINITY,
            clearance_min_pair: String::new(),
            chatter: 0,
            previous_u: [Vec::new(), Vec::new()],
            base_limit: 0,
            stages: Vec::new(),
        }
    }

    /// The tally of `records`, observed in order.
    pub fn of(model: &RobotModel, records: &[TickRecord]) -> Self {
        let mut tally = RunTally::new(model);
        for r in records {
            tally.observe(r);
        }
        tally
    }

    /// Add one tick's record.
    pub fn observe(&mut self, r: &TickRecord) {
        self.ticks += 1;
        // the run's own safe stop (a signal, a simulator fault) is not a solver failure
        if r.mode != ControlMode::Tracking && !r.run_stop {
            self.not_tracking += 1;
        }
        self.solve_ms.push(r.solve_ms);
        if let Some(status) = r.qp_status {
            self.qp_iterations.push(r.qp_iterations as f64);
            match status {
                QpStatus::BudgetLimited => self.qp_budget_limited += 1,
                QpStatus::MaxIterations | QpStatus::MaxTime => self.qp_budget_held += 1,
                _ => {}
            }
        }
        if self.stages.last().is_none_or(|s| s.span.name != r.stage) {
            if let Some(last) = self.stages.last_mut() {
                last.span.end_s = r.t;
            }
            self.stages.push(StageTally {
                span: StageSpan {
                    name: r.stage.clone(),
                    start_s: r.t,
                    end_s: r.t,
                },
                ee: ErrorTally::default(),
                base: ErrorTally::default(),
            });
        }
        let stage = self.stages.last_mut().expect("a stage was just opened");
        stage.span.end_s = r.t;
        if let Some(e) = r.ee_error_m() {
            self.ee.add(e);
            stage.ee.add(e);
        }
        if let (Some(b), true) = (r.base_reference, r.x.len() >= 2) {
            stage
                .base
                .add(((r.x[0] - b[0]).powi(2) + (r.x[1] - b[1]).powi(2)).sqrt());
        }
        self.manip_min = self.manip_min.min(r.manipulability);
        self.manip_sum += r.manipulability;
        self.manip_last = r.manipulability;
        for (j, (lower, upper)) in self.joint_limits.iter().enumerate() {
            if let Some(q) = r.x.get(3 + j) {
                self.joint_limit_violation =
                    self.joint_limit_violation.max(lower - q).max(q - upper);
            }
        }
        self.base_speed_max = self.base_speed_max.max(r.base_speed_mps);
        if r.clearance_m < self.clearance_min {
            self.clearance_min = r.clearance_m;
            self.clearance_min_pair.clone_from(&r.clearance_pair);
        }
        let [before, last] = &self.previous_u;
        if !before.is_empty() && is_chatter(before, last, &r.u, self.n_base_u) {
            self.chatter += 1;
        }
        self.base_limit += base_limit_ticks([r.u.as_slice()], &self.base_control_max);
        self.previous_u.swap(0, 1);
        self.previous_u[1].clear();
        self.previous_u[1].extend_from_slice(&r.u);
    }

    /// Ticks observed so far.
    pub fn ticks(&self) -> usize {
        self.ticks
    }

    /// The metrics; the last stage ends at `facts.duration_s`.
    pub fn finish(mut self, facts: RunFacts) -> RunMetrics {
        if let Some(last) = self.stages.last_mut() {
            last.span.end_s = last.span.end_s.max(facts.duration_s);
        }
        let RunFacts {
            behaviour,
            controller,
            sim,
            world,
            success,
            end_reason,
            duration_s,
            wall_s,
            diagnostics,
        } = facts;
        let ee = self.ee.finish();
        RunMetrics {
            behaviour,
            controller,
            sim,
            world,
            success,
            end_reason,
            duration_s,
            ticks: self.ticks,
            stages: self
                .stages
                .iter()
                .map(|s| StageMetrics {
                    name: s.span.name.clone(),
                    start_s: s.span.start_s,
                    end_s: s.span.end_s,
                    duration_s: s.span.end_s - s.span.start_s,
                    ee_position_error_m: s.ee.finish(),
                    base_position_error_m: s.base.finish(),
                })
                .collect(),
            solve_ms: summarize(&self.solve_ms).into(),
            qp_iterations: QpIterations::of(&self.qp_iterations),
            qp_budget_limited_ticks: self.qp_budget_limited,
            qp_budget_held_ticks: self.qp_budget_held,
            solver_failures: self.not_tracking,
            ee_position_error_m: MaxFinal {
                max: ee.as_ref().map_or(0.0, |e| e.max),
                r#final: ee.as_ref().map_or(f64::NAN, |e| e.r#final),
            },
            manipulability: MinMeanFinal {
                min: self.manip_min,
                mean: self.manip_sum / self.ticks.max(1) as f64,
                r#final: self.manip_last,
            },
            base_speed_max_mps: self.base_speed_max,
            collision_clearance_min_m: self.clearance_min,
            collision_clearance_min_pair: self.clearance_min_pair.clone(),
            // filled by `run_to_end` from its `ContactTracker`
            unintended_contacts: 0,
            unintended_contact_spans: Vec::new(),
            joint_limit_violation_max: self.joint_limit_violation.max(0.0),
            arm_command_chatter_ticks: self.chatter,
            base_limit_ticks: self.base_limit,
            realtime_factor: if wall_s > 0.0 {
                duration_s / wall_s
            } else {
                f64::NAN
            },
            plan_versions: Vec::new(),
            diagnostics,
            recording: None,
            perturbation: None,
            constants: Default::default(),
            door: None,
        }
    }
}

/// Ticks at which some arm joint's commanded velocity turned sharply: |u[t+1] - 2 u[t] + u[t-1]| above
/// `CHATTER_RADPS` (`u` from index `n_base_u` on). Smooth motion at 100 Hz stays far below it; a
/// command stepping once (a stage switch, a safe stop) counts twice; a plan flipping between two
/// branches counts every tick.
pub fn arm_command_chatter_ticks(s: &[TickRecord], n_base_u: usize) -> usize {
    s.windows(3)
        .filter(|w| is_chatter(&w[0].u, &w[1].u, &w[2].u, n_base_u))
        .count()
}

/// Whether the arm command `u1` turned sharply between `u0` and `u2` (see `arm_command_chatter_ticks`).
fn is_chatter(u0: &[f64], u1: &[f64], u2: &[f64], n_base_u: usize) -> bool {
    (n_base_u..u1.len().min(u0.len()).min(u2.len()))
        .any(|j| (u2[j] - 2.0 * u1[j] + u0[j]).abs() > CHATTER_RADPS)
}

/// see `arm_command_chatter_ticks`, rad/s
pub const CHATTER_RADPS: f64 = 0.5;

/// Ticks at which some base control (a wheel speed of a diff-drive base; vx, vy, omega of an omni base)
/// is commanded within 1 % of its limit `max` (`RobotModel::base_control_max`): the base driven as hard as
/// it can, e.g. spinning on the spot or fighting the arm for reach.
/// `commands`: the commanded controls u of each tick, base first.
pub fn base_limit_ticks<'a>(commands: impl IntoIterator<Item = &'a [f64]>, max: &[f64]) -> usize {
    commands
        .into_iter()
        .filter(|u| {
            max.iter()
                .zip(u.iter())
                .any(|(m, u)| u.abs() >= (1.0 - BASE_LIMIT_FRACTION) * m)
        })
        .count()
}

/// see `base_limit_ticks`
pub const BASE_LIMIT_FRACTION: f64 = 0.01;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_metrics_take_the_errors_of_their_own_ticks() {
        let rec = |t: f64, stage: &str, ee: Option<f64>, base: Option<f64>| TickRecord {
            t,
            stage: stage.into(),
            x: vec![0.0, 0.0, 0.0],
            ee_position: [0.0; 3],
            ee_reference: ee.map(|e| [e, 0.0, 0.0]),
            base_reference: base.map(|b| [0.0, b]),
            ..TickRecord::default()
        };
        let records = [
            rec(0.0, "a", Some(0.3), None),
            rec(0.5, "a", Some(0.4), None),
            rec(1.0, "b", None, Some(0.2)),
            rec(1.5, "b", None, Some(0.1)),
        ];
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        let model = RobotModel::resolve("panda-diffdrive", &robots).expect("robot");
        let m = RunTally::of(&model, &records).finish(RunFacts {
            duration_s: 2.0,
            ..RunFacts::default()
        });
        assert_eq!(m.ticks, 4);
        let [a, b] = &m.stages[..] else {
            panic!("two stages: {:?}", m.stages)
        };
        assert_eq!((a.name.as_str(), a.start_s, a.end_s), ("a", 0.0, 1.0));
        assert_eq!(a.duration_s, 1.0);
        let e = a.ee_position_error_m.as_ref().unwrap();
        assert_eq!((e.max, e.r#final), (0.4, 0.4));
        assert!((e.rms - (0.125f64).sqrt()).abs() < 1e-12);
        assert!(a.base_position_error_m.is_none());
        // the last stage lasts to the end of the run
        assert_eq!((b.start_s, b.end_s), (1.0, 2.0));
        assert!(b.ee_position_error_m.is_none());
        assert_eq!(b.base_position_error_m.as_ref().unwrap().r#final, 0.1);
        // whole-run figures: the EE error's final is the last tick that had an EE reference
        assert_eq!(
            (m.ee_position_error_m.max, m.ee_position_error_m.r#final),
            (0.4, 0.4)
        );
    }

    #[test]
    fn the_tally_counts_chatter_like_the_windowed_count() {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        let model = RobotModel::resolve("panda-diffdrive", &robots).expect("robot");
        let n = model.nu();
        let records: Vec<TickRecord> = (0..40)
            .map(|k| {
                let mut u = vec![0.0; n];
                // a step at tick 10 and a flip every tick from 20 on
                u[3] = if k >= 20 {
                    (k % 2) as f64
                } else if k >= 10 {
                    0.8
                } else {
                    0.0
                };
                TickRecord {
                    t: k as f64 * 0.01,
                    x: vec![0.0; model.nx()],
                    u,
                    ..TickRecord::default()
                }
            })
            .collect();
        let tally = RunTally::of(&model, &records).finish(RunFacts::default());
        let windowed = arm_command_chatter_ticks(&records, model.base().n_controls());
        assert_eq!(tally.arm_command_chatter_ticks, windowed);
        assert!(windowed > 20, "{windowed}");
    }

    #[test]
    fn qp_iterations_and_budget_counts_come_from_the_records() {
        let rec = |status: Option<QpStatus>, its: usize| TickRecord {
            qp_status: status,
            qp_iterations: its,
            x: vec![0.0; 3],
            ..TickRecord::default()
        };
        let records = [
            rec(Some(QpStatus::Solved), 3),
            rec(Some(QpStatus::BudgetLimited), 8),
            rec(Some(QpStatus::MaxIterations), 8),
            rec(Some(QpStatus::Solved), 4),
            rec(None, 0), // a safe stop: no QP
        ];
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        let model = RobotModel::resolve("panda-diffdrive", &robots).expect("robot");
        let m = RunTally::of(&model, &records).finish(RunFacts::default());
        let q = &m.qp_iterations;
        assert_eq!((q.median, q.p99, q.max), (6.0, 8.0, 8.0));
        assert_eq!((m.qp_budget_limited_ticks, m.qp_budget_held_ticks), (1, 1));
    }

    #[test]
    fn base_limit_ticks_counts_ticks_with_a_base_control_at_its_limit() {
        let max = [10.0, 10.0];
        let ticks: [&[f64]; 5] = [
            &[0.0, 0.0, 2.175],    // an arm joint at its limit is not counted
            &[9.95, 3.0, 0.0],     // within 1 %
            &[-3.0, -10.0, 0.0],   // at the limit, backwards
            &[9.8, -9.8, 0.0],     // 2 % below
            &[f64::NAN, 0.0, 0.0], // no command is not a limit
        ];
        assert_eq!(base_limit_ticks(ticks, &max), 2);
        assert_eq!(base_limit_ticks(ticks, &[20.0, 20.0]), 0);
    }
}
