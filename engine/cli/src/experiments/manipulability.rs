//! Table I / Fig. 4: the EE target at the origin (height 0.6 m, start orientation) from base starts
//! (-2, 0), (1, -2), (4, 0), heading 0, for both controllers; min / mean / final manipulability.
use super::{run_one, sim_word, write_outputs};
use crate::commands::run::SimChoice;
use anyhow::Result;
use serde_json::json;
use std::fmt::Write;
use std::path::Path;

pub const STARTS: [[f64; 2]; 3] = [[-2.0, 0.0], [1.0, -2.0], [4.0, 0.0]];

pub fn run(dir: &Path, sim: SimChoice, quick: bool) -> Result<bool> {
    let starts: &[[f64; 2]] = &STARTS;
    let reach_s = if quick { "12" } else { "20" };
    let mut rows = Vec::new();
    let mut report = String::from("# Manipulability (paper Table I / Fig. 4)\n\n");
    writeln!(report, "EE target (0, 0, 0.6) m with the start orientation, base heading 0, {reach_s} s per run, `{}` simulator. Manipulability is the arm's translational m(q) = sqrt(det(Jt Jt^T)) (the paper's robot and scale differ, so compare the ratio, not the values).\n", sim_word(sim))?;
    report.push_str("| start | controller | min | mean | final | final EE error [m] |\n|---|---|---|---|---|---|\n");
    let mut ok = true;
    let mut worst_gain = f64::INFINITY;
    for s in starts {
        let mut entry = json!({"start": s});
        let mut means = [0.0; 2];
        for (ci, ctl) in ["wbmpc", "ik-wbc"].iter().enumerate() {
            let label = format!("{ctl}-start_{}_{}", s[0], s[1]);
            let words: Vec<String> = [
                "reach",
                "--sim",
                &sim_word(sim),
                "--controller",
                ctl,
                "--target",
                "0,0,0.6",
                "--reach-s",
                reach_s,
                &format!("--start={},{},0", s[0], s[1]),
            ]
            .iter()
            .map(|w| w.to_string())
            .collect();
            let out = run_one(dir, &label, words)?;
            let m = &out.metrics;
            let key = if *ctl == "wbmpc" { "wbmpc" } else { "ik_wbc" };
            entry[key] = json!({"min": m.manipulability.min, "mean": m.manipulability.mean, "final": m.manipulability.r#final, "final_ee_error_m": m.ee_position_error_m.r#final, "success": m.success,
                "base_path": out.samples.iter().step_by(10).map(|t| [t.x[0], t.x[1]]).collect::<Vec<_>>()});
            means[ci] = m.manipulability.mean;
            writeln!(
                report,
                "| ({}, {}) | {ctl} | {:.4} | {:.4} | {:.4} | {:.4} |",
                s[0],
                s[1],
                m.manipulability.min,
                m.manipulability.mean,
                m.manipulability.r#final,
                m.ee_position_error_m.r#final
            )?;
        }
        let better = ["min", "mean", "final"]
            .iter()
            .all(|k| entry["wbmpc"][k].as_f64() >= entry["ik_wbc"][k].as_f64());
        ok &= better;
        worst_gain = worst_gain.min(means[0] / means[1] - 1.0);
        entry["wbmpc_at_least_as_good"] = json!(better);
        rows.push(entry);
    }
    writeln!(report, "\nWBMPC at least as good as the baseline on min, mean and final manipulability at every start: **{}**. Smallest gain in mean manipulability: {:.1} % (paper: 36 % in the worst case at (4, 0)).", if ok { "yes" } else { "no" }, 100.0 * worst_gain)?;
    let mut any_lost = false;
    for r in &rows {
        let lost: Vec<&str> = ["min", "mean", "final"]
            .into_iter()
            .filter(|k| r["wbmpc"][*k].as_f64() < r["ik_wbc"][*k].as_f64())
            .collect();
        if !lost.is_empty() {
            any_lost = true;
            writeln!(
                report,
                "\n- From {}: WBMPC is below the baseline on {}.",
                r["start"],
                lost.join(", ")
            )?;
        }
        for (key, name) in [("wbmpc", "WBMPC"), ("ik_wbc", "the baseline")] {
            if r[key]["final_ee_error_m"].as_f64().unwrap_or(0.0) > 0.01 {
                writeln!(report, "\n- From {}: {name} did not reach the target (final EE error {:.3} m), so its manipulability is not comparable there.", r["start"], r[key]["final_ee_error_m"].as_f64().unwrap_or(f64::NAN))?;
            }
        }
    }
    if any_lost {
        report.push_str("\nThis does not reproduce the paper's Table I. Not yet explained; candidates, none verified: the weight mapping (the baseline climbs the manipulability gradient at every tick with the same w_m, and without that term the MPC beats it from every start), and the MPC moving the arm toward the target while the base still turns, which lowers m(q) early.\n");
    }
    report.push_str("\nBase paths are in metrics.json (`starts[i].wbmpc.base_path`, every 0.1 s) and in each run folder.\n");
    match super::figures::manipulability_paths(dir, &rows) {
        Ok(_) => report.push_str(
            "\n![base paths](base_paths.png): every base path, WBMPC solid, IK-WBC dashed.\n",
        ),
        Err(e) => eprintln!("[experiment] manipulability: figure not written: {e:#}"),
    }
    write_outputs(
        dir,
        &json!({"experiment": "manipulability", "sim": sim_word(sim), "starts": rows, "wbmpc_at_least_as_good": ok}),
        &report,
    )?;
    print!("{report}");
    Ok(ok)
}
