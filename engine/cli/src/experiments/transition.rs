//! Fig. 6: the EE pose is fixed while the base is commanded backward; the priority shifts from the EE
//! task to the base task at 7 s (behaviours/transition.rhai, manipulability off). The measure is the max
//! base speed during the transition, for both controllers (the paper: 0.108 vs 0.229 m/s, -53 %).
use super::{run_one, sim_word, write_outputs};
use crate::commands::run::SimChoice;
use crate::paths;
use anyhow::Result;
use serde_json::json;
use std::fmt::Write;
use std::path::Path;

pub const SWITCH_S: f64 = 7.0;

/// Max base speed from the moment the switch enters the MPC horizon (2 s before) to the end of the run.
pub fn transition_speed(samples: &[crate::run::TickSample]) -> f64 {
    samples
        .iter()
        .filter(|t| t.t >= SWITCH_S - 2.0)
        .map(|t| t.base_speed_mps)
        .fold(0.0, f64::max)
}

pub fn run(dir: &Path, sim: SimChoice, _quick: bool) -> Result<bool> {
    let file = paths::project_root()?
        .join("behaviours/transition.rhai")
        .display()
        .to_string();
    let mut speeds = [0.0; 2];
    let mut report = String::from("# Task priority transition (paper Fig. 6)\n\n");
    writeln!(report, "`behaviours/transition.rhai`: EE pose held, base commanded backward, priority switches from the EE task to the base task at {SWITCH_S} s, manipulability term off, `{}` simulator. Max base speed from {:.0} s (when the switch enters the 2 s horizon) to the end.\n", sim_word(sim), SWITCH_S - 2.0)?;
    report.push_str("| controller | max base speed [m/s] | final EE error [m] |\n|---|---|---|\n");
    let mut runs = Vec::new();
    for (i, ctl) in ["wbmpc", "ik-wbc"].iter().enumerate() {
        let out = run_one(
            dir,
            ctl,
            vec![
                file.clone(),
                "--sim".into(),
                sim_word(sim),
                "--controller".into(),
                ctl.to_string(),
            ],
        )?;
        speeds[i] = transition_speed(&out.samples);
        writeln!(
            report,
            "| {ctl} | {:.3} | {:.3} |",
            speeds[i], out.metrics.ee_position_error_m.r#final
        )?;
        runs.push(json!({"controller": ctl, "base_speed": out.samples.iter().step_by(5).map(|t| [t.t, t.base_speed_mps]).collect::<Vec<_>>()}));
    }
    let reduction = 1.0 - speeds[0] / speeds[1];
    let ok = reduction >= 0.5;
    if !ok {
        report.push_str("\nThis does not reproduce the paper's Fig. 6. Measured: both controllers leave the base behind its reference while the EE has priority (the arm reaches its limit); at the switch the MPC closes that gap close to its wheel-speed limit (its control cost R on the wheels is small next to the base weight), while the baseline's proportional task gain closes it more slowly. The preview starts the MPC's motion only ~0.2 s before the switch, because moving earlier would cost EE error at the knots that still give the EE priority.\n");
    }
    writeln!(
        report,
        "\nReduction of the max base speed by the WBMPC: {:.0} % (target >= 50 %; paper 53 %).",
        100.0 * reduction
    )?;
    write_outputs(
        dir,
        &json!({"experiment": "transition", "sim": sim_word(sim), "base_speed_max_mps": {"wbmpc": speeds[0], "ik_wbc": speeds[1]}, "reduction": reduction, "runs": runs}),
        &report,
    )?;
    print!("{report}");
    Ok(ok)
}
