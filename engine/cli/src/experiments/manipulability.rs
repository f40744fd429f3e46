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
                "base_path": out.samples.iter().step_by(10).map(|t| [t.x[0], t.x[1]]).collect::<Vec<_>>(),
                "start_m": out.samples.first().map_or(f64::NAN, |t| t.manipulability),
                "final_target_bearing_deg": out.samples.last().map_or(f64::NAN, |t| target_bearing_deg(&t.x))});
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
        explain_loss(&mut report, &rows)?;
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

/// Bearing of the EE target (the origin) in the base frame at state x, degrees (0 = ahead, 180 = behind).
fn target_bearing_deg(x: &[f64]) -> f64 {
    let (dx, dy) = (-x[0], -x[1]);
    let (c, sn) = (x[2].cos(), x[2].sin());
    (-sn * dx + c * dy).atan2(c * dx + sn * dy).to_degrees()
}

/// What the runs show when WBMPC is below the baseline somewhere (measured values from `rows`).
fn explain_loss(report: &mut String, rows: &[serde_json::Value]) -> Result<()> {
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    report.push_str("\nThis does not reproduce the paper's Table I. What the runs show:\n\n| start | controller | m at t = 0 | min | final | target bearing in the base frame at the end [deg] |\n|---|---|---|---|---|---|\n");
    for r in rows {
        for (key, name) in [("wbmpc", "wbmpc"), ("ik_wbc", "ik-wbc")] {
            let c = &r[key];
            writeln!(
                report,
                "| {} | {name} | {:.4} | {:.4} | {:.4} | {:.0} |",
                r["start"],
                f(&c["start_m"]),
                f(&c["min"]),
                f(&c["final"]),
                f(&c["final_target_bearing_deg"])
            )?;
        }
    }
    report.push_str("\n- **min**: both controllers start in the same ready pose, and the baseline's minimum is (nearly) that start value: its per-tick gradient ascent only raises m. The MPC moves the arm toward the target from the first tick and dips a few percent below the start, so it cannot win the min column from this start pose. (The paper's minima differ between the controllers, so its start or its metric must differ.)\n");
    report.push_str("- **final / mean**: the baseline ends facing the target (bearing near 0). Measured on 2026-12-12: in the kinematic simulator it then reaches the same final m from every start (0.233; the MPC ends there too where it faces the target, so it is presumably the best the null space offers at this EE pose); in pybullet from (4, 0) it ends lower (joint 7 on its damper stop after the base turned round, see `IkWbcSettings`). Where the MPC's bearing above is far from 0, it settled in another local optimum with the target beside or behind the base, which a 2 s horizon with a non-holonomic base does not leave (presumably because turning the base round with the EE held passes through configurations of lower m). How the baseline gets there (measured on 2026-12-12, kinematic, with a temporary build setting Haviland's base-orientation gain k_eps to 0): from (4, 0) its run is unchanged (final 0.233): it reverses straight along the line to the target and past it, a myopic path that happens to end in the forward-reaching pose, while the MPC stops in front of the target with the arm reaching back; from (1, -2) without k_eps it stalls 1.03 m from the target (as `IkWbcSettings` documents), so there the heading term (which the MPC does not have, as in the paper) is what turns it to face the target.\n");
    report.push_str("- **the weight mapping is not what separates them**: per unit of w_m the two terms ask for the same trade-off. The MPC's knot cost w_m / m balances a task error e where 2 w Q J^T e = (w_m / m^2) grad m; the baseline's term c_m d/dt(w_m / m) against w Q ||J u + k e||^2 balances at u = 0 where 2 w Q k J^T e = c_m (w_m / m^2) grad m: the same offset with c_m = k = 1 (the defaults). In the null space both ascend at a rate set by the shared R: the baseline at u = c_m (w_m / m^2) grad m / (2 R), the MPC, for a constant rate over its N dt = 2 s horizon, at (w_m / m^2) grad m N dt / (4 R), the same. Sweeping w_m (0, 0.003, 0.01, 0.03, `wbmpc run reach --manipulability-weight`, kinematic, 20 s) moves both controllers together and does not change which starts the MPC loses. Only near the target does the baseline treat the term differently: its task stiffening (x up to 100 within 5 cm, Haviland's slack cost) keeps the term from pulling the EE off target, while the MPC keeps a mm-level steady EE offset.\n");
    Ok(())
}
