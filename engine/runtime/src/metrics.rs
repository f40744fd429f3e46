//! `metrics.json` of a run, summarised from its tick records. Scripts and CI read these keys: keep them
//! stable. Also the timing statistics (median / p95 / p99 / max) the benchmarks report.
use crate::tick_record::TickRecord;
use serde::Serialize;
use wbmpc_core::model::RobotModel;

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

impl MaxRmsFinal {
    /// None for no samples.
    fn of(errors: &[f64]) -> Option<Self> {
        let last = *errors.last()?;
        Some(MaxRmsFinal {
            max: errors.iter().copied().fold(0.0, f64::max),
            rms: (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt(),
            r#final: last,
        })
    }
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

impl StageMetrics {
    /// The figures of `span` from the records whose time falls in it: from its start to before its
    /// end, or to its end for the `last` stage of a run (a record's stage name is not needed, so the
    /// lean records of long runs give the same figures).
    pub fn of(span: &StageSpan, records: &[TickRecord], last: bool) -> Self {
        let inside = records
            .iter()
            .filter(|r| r.t >= span.start_s && (r.t < span.end_s || (last && r.t <= span.end_s)));
        let (mut ee, mut base) = (Vec::new(), Vec::new());
        for r in inside {
            if let Some(e) = r.ee_error_m() {
                ee.push(e);
            }
            if let (Some(b), true) = (r.base_reference, r.x.len() >= 2) {
                base.push(((r.x[0] - b[0]).powi(2) + (r.x[1] - b[1]).powi(2)).sqrt());
            }
        }
        StageMetrics {
            name: span.name.clone(),
            start_s: span.start_s,
            end_s: span.end_s,
            duration_s: span.end_s - span.start_s,
            ee_position_error_m: MaxRmsFinal::of(&ee),
            base_position_error_m: MaxRmsFinal::of(&base),
        }
    }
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

#[derive(Clone, Debug, Serialize)]
pub struct RunMetrics {
    pub behaviour: String,
    pub controller: String,
    pub sim: String,
    pub world: String,
    pub success: bool,
    /// why the run ended: "finished", "time_limit", "safe_stop", "sim_error: ..."
    pub end_reason: String,
    pub duration_s: f64,
    pub ticks: usize,
    pub stages: Vec<StageMetrics>,
    pub solve_ms: SolveMs,
    pub solver_failures: usize,
    pub ee_position_error_m: MaxFinal,
    pub manipulability: MinMeanFinal,
    pub base_speed_max_mps: f64,
    pub collision_clearance_min_m: f64,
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

#[allow(clippy::too_many_arguments)]
pub fn summarize_run(
    behaviour: String,
    controller: &str,
    sim: &str,
    world: String,
    success: bool,
    end_reason: String,
    duration_s: f64,
    wall_s: f64,
    stages: Vec<StageSpan>,
    solver_failures: usize,
    diagnostics: Vec<String>,
    model: &RobotModel,
    s: &[TickRecord],
) -> RunMetrics {
    let solve: Vec<f64> = s.iter().map(|t| t.solve_ms).collect();
    let errs: Vec<f64> = s.iter().filter_map(TickRecord::ee_error_m).collect();
    let manip: Vec<f64> = s.iter().map(|t| t.manipulability).collect();
    let mut jl: f64 = 0.0;
    for t in s {
        for (j, joint) in model.arm_joints().iter().enumerate() {
            jl = jl
                .max(joint.lower - t.x[3 + j])
                .max(t.x[3 + j] - joint.upper);
        }
    }
    RunMetrics {
        behaviour,
        controller: controller.into(),
        sim: sim.into(),
        world,
        success,
        end_reason,
        duration_s,
        ticks: s.len(),
        stages: stages
            .iter()
            .enumerate()
            .map(|(i, sp)| StageMetrics::of(sp, s, i + 1 == stages.len()))
            .collect(),
        solve_ms: summarize(&solve).into(),
        solver_failures,
        ee_position_error_m: MaxFinal {
            max: errs.iter().cloned().fold(0.0, f64::max),
            r#final: errs.last().copied().unwrap_or(f64::NAN),
        },
        manipulability: MinMeanFinal {
            min: manip.iter().cloned().fold(f64::INFINITY, f64::min),
            mean: manip.iter().sum::<f64>() / manip.len().max(1) as f64,
            r#final: manip.last().copied().unwrap_or(f64::NAN),
        },
        base_speed_max_mps: s.iter().map(|t| t.base_speed_mps).fold(0.0, f64::max),
        collision_clearance_min_m: s
            .iter()
            .map(|t| t.clearance_m)
            .fold(f64::INFINITY, f64::min),
        joint_limit_violation_max: jl.max(0.0),
        arm_command_chatter_ticks: arm_command_chatter_ticks(s, model.base().n_controls()),
        base_limit_ticks: base_limit_ticks(
            s.iter().map(|t| t.u.as_slice()),
            model.base_control_max(),
        ),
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

/// Ticks at which some arm joint's commanded velocity turned sharply: |u[t+1] - 2 u[t] + u[t-1]| above
/// `CHATTER_RADPS` (`u` from index `n_base_u` on). Smooth motion at 100 Hz stays far below it; a
/// command stepping once (a stage switch, a safe stop) counts twice; a plan flipping between two
/// branches counts every tick.
pub fn arm_command_chatter_ticks(s: &[TickRecord], n_base_u: usize) -> usize {
    s.windows(3)
        .filter(|w| {
            (n_base_u..w[1].u.len())
                .any(|j| (w[2].u[j] - 2.0 * w[1].u[j] + w[0].u[j]).abs() > CHATTER_RADPS)
        })
        .count()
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
        let span = |n: &str, a: f64, b: f64| StageSpan {
            name: n.into(),
            start_s: a,
            end_s: b,
        };
        let a = StageMetrics::of(&span("a", 0.0, 1.0), &records, false);
        assert_eq!(a.duration_s, 1.0);
        let e = a.ee_position_error_m.unwrap();
        assert_eq!((e.max, e.r#final), (0.4, 0.4));
        assert!((e.rms - (0.125f64).sqrt()).abs() < 1e-12);
        assert!(a.base_position_error_m.is_none());
        let b = StageMetrics::of(&span("b", 1.0, 1.5), &records, true);
        assert!(b.ee_position_error_m.is_none());
        assert_eq!(b.base_position_error_m.unwrap().r#final, 0.1);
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
