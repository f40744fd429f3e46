//! Fig. 6: the EE pose is fixed while the base is commanded backward; the priority shifts from the EE
//! task to the base task at 7 s (behaviours/transition.rhai, manipulability off). The measure is the max
//! base speed during the transition, for both controllers (the paper: 0.108 vs 0.229 m/s, -53 %).
//!
//! Besides the behaviour as shipped, a control variant runs the same file with the base task off
//! before the switch (`BASE_W_BEFORE = 0`): both controllers then reach the switch with the same lag,
//! so its reduction is the preview's alone (in the shipped behaviour part of the reduction comes from
//! the MPC tracking the base line more closely while the EE has priority). `--quick` skips it.
//!
//! Also measured (2026-12-12, not run here): the base weight ramped in after the switch
//! (`.ramp(BASE_W_BEFORE, 1.0)` / `2.0` on the base task of the second stage) lowers the baseline's
//! peak more than the MPC's: reductions 37 % / 30 % kinematic, 34 % / 27 % pybullet.
use super::{run_one, sim_word, write_outputs};
use crate::commands::run::{RunArgs, SimChoice};
use crate::paths;
use anyhow::{Context, Result};
use serde_json::json;
use std::fmt::Write;
use std::path::Path;
use wbmpc_runtime::TickRecord;

pub const SWITCH_S: f64 = 7.0;
/// the MPC's horizon (N = 20 knots of 0.1 s): the switch enters it this long before SWITCH_S
const PREVIEW_S: f64 = 2.0;
const CONTROL_LINE: &str = "const BASE_W_BEFORE = ";

/// Max base speed from the moment the switch enters the MPC horizon (2 s before) to the end of the run.
pub fn transition_speed(samples: &[TickRecord]) -> f64 {
    samples
        .iter()
        .filter(|t| t.t >= SWITCH_S - PREVIEW_S)
        .map(|t| t.base_speed_mps)
        .fold(0.0, f64::max)
}

/// The first tick at or after `at`, within 0.1 s, that has a base reference, with that reference
/// (None when no base-position task is weighted then).
fn base_reference_near(samples: &[TickRecord], at: f64) -> Option<(&TickRecord, [f64; 2])> {
    samples
        .iter()
        .filter(|t| t.t >= at - 1e-9 && t.t <= at + 0.1)
        .find_map(|t| t.base_reference.map(|r| (t, r)))
}

/// Distance of the base from its reference at `at` (`base_reference_near`; NaN without one).
fn base_lag(samples: &[TickRecord], at: f64) -> f64 {
    base_reference_near(samples, at).map_or(f64::NAN, |(t, r)| {
        ((r[0] - t.x[0]).powi(2) + (r[1] - t.x[1]).powi(2)).sqrt()
    })
}

/// Min, mean and max base speed over [from, to) s.
fn speed_over(samples: &[TickRecord], from: f64, to: f64) -> [f64; 3] {
    let v: Vec<f64> = samples
        .iter()
        .filter(|t| t.t >= from && t.t < to)
        .map(|t| t.base_speed_mps)
        .collect();
    if v.is_empty() {
        return [f64::NAN; 3];
    }
    [
        v.iter().cloned().fold(f64::INFINITY, f64::min),
        v.iter().sum::<f64>() / v.len() as f64,
        v.iter().cloned().fold(0.0, f64::max),
    ]
}

/// Speed of the base reference between `from` and `to` s (NaN without a weighted base task then).
fn reference_speed(samples: &[TickRecord], from: f64, to: f64) -> f64 {
    match (
        base_reference_near(samples, from),
        base_reference_near(samples, to),
    ) {
        (Some((_, a)), Some((_, b))) => {
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() / (to - from)
        }
        _ => f64::NAN,
    }
}

fn metres(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "-".into()
    }
}

struct Pair {
    speed: [f64; 2],
    lag_preview: [f64; 2],
    lag_switch: [f64; 2],
    ee_final: [f64; 2],
    chatter: [usize; 2],
    /// min, mean, max base speed while the switch is in the MPC's horizon, after its first 0.2 s
    preview_speed: [[f64; 3]; 2],
    /// speed of the base line over the preview
    line_speed: f64,
    series: Vec<serde_json::Value>,
}

impl Pair {
    fn reduction(&self) -> f64 {
        1.0 - self.speed[0] / self.speed[1]
    }
}

fn run_pair(dir: &Path, prefix: &str, file: &str, sim: SimChoice) -> Result<Pair> {
    let mut p = Pair {
        speed: [0.0; 2],
        lag_preview: [0.0; 2],
        lag_switch: [0.0; 2],
        ee_final: [0.0; 2],
        chatter: [0; 2],
        preview_speed: [[f64::NAN; 3]; 2],
        line_speed: f64::NAN,
        series: Vec::new(),
    };
    for (i, ctl) in ["wbmpc", "ik-wbc"].iter().enumerate() {
        let out = run_one(
            dir,
            &format!("{prefix}{ctl}"),
            RunArgs {
                behaviour: file.to_string(),
                sim,
                controller: ctl.parse().map_err(anyhow::Error::msg)?,
                ..RunArgs::default()
            },
        )?;
        p.speed[i] = transition_speed(&out.records);
        p.lag_preview[i] = base_lag(&out.records, SWITCH_S - PREVIEW_S);
        p.lag_switch[i] = base_lag(&out.records, SWITCH_S);
        p.ee_final[i] = out.metrics.ee_position_error_m.r#final;
        p.chatter[i] = out.metrics.arm_command_chatter_ticks;
        p.preview_speed[i] = speed_over(&out.records, SWITCH_S - PREVIEW_S + 0.2, SWITCH_S);
        if i == 0 {
            p.line_speed = reference_speed(&out.records, SWITCH_S - PREVIEW_S, SWITCH_S);
        }
        p.series.push(json!({"controller": ctl, "base_speed": out.records.iter().step_by(5).map(|t| [t.t, t.base_speed_mps]).collect::<Vec<_>>()}));
    }
    Ok(p)
}

fn table(report: &mut String, p: &Pair) -> Result<()> {
    report.push_str("| controller | max base speed [m/s] | base lag at 5 s [m] | base lag at 7 s [m] | final EE error [m] | arm command chatter [ticks] |\n|---|---|---|---|---|---|\n");
    for (i, ctl) in ["wbmpc", "ik-wbc"].iter().enumerate() {
        writeln!(
            report,
            "| {ctl} | {:.3} | {} | {} | {:.3} | {} |",
            p.speed[i],
            metres(p.lag_preview[i]),
            metres(p.lag_switch[i]),
            p.ee_final[i],
            p.chatter[i]
        )?;
    }
    writeln!(
        report,
        "\nReduction of the max base speed by the WBMPC: {:.0} % (target >= 50 %; paper 53 %).",
        100.0 * p.reduction()
    )?;
    Ok(())
}

pub fn run(dir: &Path, sim: SimChoice, quick: bool) -> Result<bool> {
    let path = paths::project_root()?.join("behaviours/transition.rhai");
    let file = path.display().to_string();
    let mut report = String::from("# Task priority transition (paper Fig. 6)\n\n");
    writeln!(report, "`behaviours/transition.rhai`: EE pose held, base commanded backward (a line of 1 m in 10 s), priority switches from the EE task to the base task at {SWITCH_S} s, light wheel-speed cost in both stages, manipulability term off, `{}` simulator. Max base speed from {:.0} s (when the switch enters the MPC's 2 s horizon) to the end; base lag = distance of the base from its line.\n", sim_word(sim), SWITCH_S - PREVIEW_S)?;
    let main = run_pair(dir, "", &file, sim)?;
    table(&mut report, &main)?;
    let ok = main.reduction() >= 0.5;

    let mut control_json = serde_json::Value::Null;
    if !quick {
        // the same behaviour with the base task off before the switch: equal lags, the preview alone
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {file}"))?;
        let line = text
            .lines()
            .find(|l| l.starts_with(CONTROL_LINE))
            .with_context(|| format!("{file} has no line starting '{CONTROL_LINE}'"))?;
        std::fs::create_dir_all(dir)?;
        let variant = dir.join("transition_preview_only.rhai");
        std::fs::write(&variant, text.replace(line, &format!("{CONTROL_LINE}0.0;")))?;
        let control = run_pair(dir, "preview_only-", &variant.display().to_string(), sim)?;
        writeln!(report, "\n## Control: the preview alone\n\nThe same behaviour with the base task off before the switch (`BASE_W_BEFORE = 0`, `{}`): the base stays where it is until the switch under both controllers, so both reach it with the same lag and only the MPC's preview can spread the catch-up.\n", variant.display())?;
        table(&mut report, &control)?;
        control_json = json!({"base_speed_max_mps": {"wbmpc": control.speed[0], "ik_wbc": control.speed[1]}, "reduction": control.reduction(), "base_lag_at_switch_m": {"wbmpc": control.lag_switch[0], "ik_wbc": control.lag_switch[1]}, "runs": control.series});
    }

    report.push_str("\n## Reading\n\n");
    writeln!(report, "Both controllers run the same file with the same weights. While the EE has priority the base falls behind its line, and after the switch the stiff base task makes every controller close that gap. The baseline sees only the current weights: it starts closing the gap at the switch with its task gain k = 1/s, so its peak is about k times the lag at 7 s. The MPC sees the next stage's base weight from {:.0} s on (the switch enters its 2 s horizon) and spreads the catch-up over the preview: its lag at 7 s is mostly closed already, and its peak is about its lag at 5 s divided by the preview time, plus the line's own speed. For equal lags that puts the reduction near 1 - 1/(k T) = 50 % at best (T = 2 s, the paper's horizon), less the line's speed: the control run measures the preview alone. In the shipped behaviour the MPC also tracks the line more closely while the EE has priority (its lag at 5 s is smaller than the baseline's under the same weights), which adds a few points. The paper's 0.108 vs 0.229 m/s (-53 %) is close to the same bound.", SWITCH_S - PREVIEW_S)?;
    if !ok {
        report.push_str("\nThe 50 % target is not reached in this run (see the table).\n");
    }
    let [lo, mean, hi] = main.preview_speed[0];
    writeln!(report, "\nMeasured in this run: the MPC's base speed from {:.1} to {SWITCH_S:.1} s (the switch in its horizon) is {lo:.3} / {mean:.3} / {hi:.3} m/s (min / mean / max), a plateau. It catches up at a nearly constant speed, which gives the lowest peak for the lag it has when the switch enters its horizon: {} m at {:.0} s over {PREVIEW_S:.0} s, less the {} m it leaves for after the switch, plus the line's own {:.3} m/s, is {:.3} m/s. A lower peak needs a smaller lag when the switch enters the horizon (the weights before the switch) or a longer preview (the horizon); the baseline's peak is set by its lag at the switch ({} m) and its gain.", SWITCH_S - PREVIEW_S + 0.2, metres(main.lag_preview[0]), SWITCH_S - PREVIEW_S, metres(main.lag_switch[0]), main.line_speed, (main.lag_preview[0] - main.lag_switch[0]) / PREVIEW_S + main.line_speed, metres(main.lag_switch[1]))?;
    report.push_str("\nThe MPC's max sits on a 10 Hz sawtooth of its commanded base speed (measured in pybullet: 0.212 to 0.237 m/s in the last 0.1 s before the switch). The switch moves one knot closer every 0.1 s (the paper's rule: the new weights for knots k > (t_s - t) / dt), and each such step raises the optimal catch-up speed before the tick-by-tick re-planning relaxes it again.\n");
    report.push_str("\nArm command chatter counts the ticks at which an arm joint's commanded velocity turned by more than 0.5 rad/s (`arm_command_chatter_ticks` of each run's metrics.json). Once the base backs away from the held EE, the arm stretches toward a pose it cannot reach, where the Gauss-Newton model misses the curvature of the EE cost. With a fixed Levenberg-Marquardt term (1e-2, before commit dace089) the MPC's plan flipped between a stretched and a folded elbow every tick from 5 s on (986 of 1501 ticks kinematic, +-2 rad/s on joint 4), and in pybullet the base speed carried that chatter into the max (0.240 m/s then). The adaptive term (`OcpSettings::lm_damping_max`) raises the damping while the model mispredicts its own steps and leaves a few ticks.\n");
    report.push_str("\nWithout a wheel-speed cost (the earlier version of this behaviour: EE 100 / base 10, then EE 1 / base 100) the MPC does not spread the catch-up at all: its control cost on the wheels (R = 1e-3) is tiny next to the base weight, so closing the gap at the wheel-speed limit right at the switch is its optimum (measured then: 1.0 vs 0.28 m/s kinematic, 0.65 vs 0.31 m/s pybullet). For a pure lag, with one wheel cost shared by both controllers, the MPC's feedback gain (1/sqrt(rho), rho = wheel cost / base weight per unit of speed) is about twice the baseline's (k/(1 + rho)) or more, for any shared wheel cost (a single-integrator estimate; with the 2 s horizon the MPC's gain is tanh(T / sqrt(rho)) / sqrt(rho), still 1.88x or more): a lower peak has to come from starting early, i.e. from the preview.\n");
    write_outputs(
        dir,
        &json!({"experiment": "transition", "sim": sim_word(sim), "base_speed_max_mps": {"wbmpc": main.speed[0], "ik_wbc": main.speed[1]}, "reduction": main.reduction(), "base_lag_at_switch_m": {"wbmpc": main.lag_switch[0], "ik_wbc": main.lag_switch[1]}, "arm_command_chatter_ticks": {"wbmpc": main.chatter[0], "ik_wbc": main.chatter[1]}, "preview_speed_mps": {"wbmpc": main.preview_speed[0], "ik_wbc": main.preview_speed[1], "from_s": SWITCH_S - PREVIEW_S + 0.2, "to_s": SWITCH_S, "order": "min, mean, max"}, "base_line_speed_mps": main.line_speed, "runs": main.series, "preview_only": control_json}),
        &report,
    )?;
    print!("{report}");
    Ok(ok)
}
