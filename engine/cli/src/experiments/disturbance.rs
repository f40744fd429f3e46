//! Fig. 5: the EE holds a fixed pose with no base reference (behaviours/hold_under_push.rhai) while
//! external pushes hit the base and the arm in pybullet; the measure is the max EE position error
//! (the paper: within 0.05 m).
//!
//! The behaviour's stage asks the MPC to reject disturbances (`reject_disturbances: true`: it estimates
//! the arm joints' velocity offsets and compensates them). A control run of the same file without it
//! shows what the estimate does; `--quick` skips it.
use super::{run_one, write_outputs};
use crate::commands::run::{RunArgs, SimChoice};
use crate::paths;
use anyhow::{bail, Context, Result};
use serde_json::json;
use std::fmt::Write;
use std::path::Path;
use wbmpc_core::model::RobotModel;
use wbmpc_runtime::Push;

/// Where a push lands: the robot file's base link, or its hand (the link the gripper's fingers hang from, the EE
/// link without a gripper). Named by role so the experiment runs on any robot file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PushAt {
    Base,
    Hand,
}

/// (t_s, where, force N (world frame), duration s)
pub const PUSHES: [(f64, PushAt, [f64; 3], f64); 4] = [
    (3.0, PushAt::Base, [0.0, 120.0, 0.0], 0.5),
    (7.0, PushAt::Base, [150.0, 0.0, 0.0], 0.5),
    (11.0, PushAt::Hand, [0.0, -30.0, 0.0], 0.4),
    (15.0, PushAt::Base, [-100.0, -100.0, 0.0], 0.5),
];

/// The link a push at `at` is applied to on `model`.
pub fn push_link(model: &RobotModel, at: PushAt) -> String {
    match at {
        PushAt::Base => model.base_link().to_string(),
        PushAt::Hand => model
            .gripper()
            .map(|g| g.hand_link.clone())
            .unwrap_or_else(|| model.ee_link().to_string()),
    }
}

/// The pushes with their links resolved on the default robot.
fn resolved_pushes() -> Result<Vec<Push>> {
    let model = crate::commands::model::load_robot(crate::commands::model::DEFAULT_ROBOT)?;
    Ok(PUSHES
        .iter()
        .map(|(t, at, f, d)| Push {
            t_s: *t,
            link: push_link(&model, *at),
            force_n: *f,
            duration_s: *d,
        })
        .collect())
}

const REJECT_KEY: &str = "reject_disturbances: true";

/// The max EE position error of a run, and of each push until the next (or the end).
fn errors(samples: &[wbmpc_runtime::TickRecord], pushes: &[Push]) -> Vec<f64> {
    pushes
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let t = &p.t_s;
            let until = pushes.get(i + 1).map_or(f64::INFINITY, |p| p.t_s);
            samples
                .iter()
                .filter(|s| s.t >= *t && s.t < until)
                .filter_map(|s| {
                    s.ee_reference.map(|r| {
                        (0..3)
                            .map(|a| (s.ee_position[a] - r[a]).powi(2))
                            .sum::<f64>()
                            .sqrt()
                    })
                })
                .fold(0.0, f64::max)
        })
        .collect()
}

fn run_args(file: &str, pushes: &[Push]) -> RunArgs {
    RunArgs {
        behaviour: file.to_string(),
        sim: SimChoice::Pybullet,
        push: pushes.to_vec(),
        ..RunArgs::default()
    }
}

pub fn run(dir: &Path, sim: SimChoice, quick: bool) -> Result<bool> {
    if sim != SimChoice::Pybullet {
        bail!("the disturbance experiment needs physics: run it with --sim pybullet");
    }
    let path = paths::project_root()?.join("behaviours/hold_under_push.rhai");
    let file = path.display().to_string();
    let pushes: &[Push] = &resolved_pushes()?;
    let out = run_one(dir, "wbmpc", run_args(&file, pushes))?;
    let m = &out.metrics;
    let err = m.ee_position_error_m.max;
    let base_shift = out
        .records
        .iter()
        .map(|t| {
            ((t.x[0] - out.records[0].x[0]).powi(2) + (t.x[1] - out.records[0].x[1]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    let ok = err <= 0.05;
    let mut report = String::from("# Disturbance rejection (paper Fig. 5)\n\n");
    writeln!(report, "`behaviours/hold_under_push.rhai` (EE pose fixed, no base reference, the stage with `{REJECT_KEY}`) in pybullet with these pushes:\n")?;
    report.push_str("| t [s] | link | force [N] | duration [s] |\n|---|---|---|---|\n");
    for p in pushes {
        let (t, link, f, d) = (p.t_s, &p.link, p.force_n, p.duration_s);
        writeln!(
            report,
            "| {t} | {link} | ({}, {}, {}) | {d} |",
            f[0], f[1], f[2]
        )?;
    }
    writeln!(report, "\nMax EE position error: **{err:.4} m** (target <= 0.05 m); final {:.4} m. The base moved up to {base_shift:.3} m from its start to absorb the pushes.", m.ee_position_error_m.r#final)?;
    let per_push = errors(&out.records, pushes);
    let mut control_json = serde_json::Value::Null;
    let mut control_per_push = Vec::new();
    if !quick {
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {file}"))?;
        if !text.contains(REJECT_KEY) {
            bail!("{file} has no '{REJECT_KEY}' to switch off for the control run");
        }
        std::fs::create_dir_all(dir)?;
        let variant = dir.join("hold_under_push_no_estimate.rhai");
        std::fs::write(
            &variant,
            text.replace(REJECT_KEY, "reject_disturbances: false"),
        )?;
        let control = run_one(
            dir,
            "no_estimate",
            run_args(&variant.display().to_string(), pushes),
        )?;
        control_per_push = errors(&control.records, pushes);
        control_json = json!({"ee_position_error_max_m": control.metrics.ee_position_error_m.max, "ee_position_error_max_per_push_m": control_per_push});
    }
    report.push_str("\n| push at [s] | link | max EE error until the next push [m] |");
    if !quick {
        report.push_str(" without the estimate [m] |\n|---|---|---|---|\n");
    } else {
        report.push_str("\n|---|---|---|\n");
    }
    for (i, Push { t_s: t, link, .. }) in pushes.iter().enumerate() {
        write!(report, "| {t} | {link} | {:.4} |", per_push[i])?;
        if let Some(c) = control_per_push.get(i) {
            write!(report, " {c:.4} |")?;
        }
        report.push('\n');
    }
    report.push_str("\nThe pushes on the base are absorbed by the base and arm moving together (the EE error stays at its hold level). The push on the hand holds the arm's joints back against pybullet's joint controllers, which follow the MPC's velocity commands through their damping (`sim/`): without the estimate the MPC, whose model has the joints move as commanded, settles where its restoring command balances the push, and the hold weight hardly matters there (1 / 10 / 100 gave 0.0533 / 0.0503 / 0.0499 m, measured before the estimate existed). With `reject_disturbances` it sees the joints move slower than commanded, estimates the offset (time constant 0.1 s, `ControllerSettings::disturbance_time_constant_s`) and commands that much more until the arm is back. The estimate stays off where the arm pushes against a constraint on purpose: on in every stage of the door behaviour it winds up against the grasped handle and the door failed 5 of 5.\n");
    let ee: Vec<_> = out.records.iter().step_by(5).map(|t| json!({"t": t.t, "ee": t.ee_position, "ref": t.ee_reference, "base": [t.x[0], t.x[1]]})).collect();
    let pushes_json = serde_json::to_value(pushes)?;
    write_outputs(
        dir,
        &json!({"experiment": "disturbance", "sim": "pybullet", "ee_position_error_max_m": err, "pushes": pushes_json, "base_displacement_max_m": base_shift, "ee_position_error_max_per_push_m": per_push, "without_estimate": control_json, "trace": ee}),
        &report,
    )?;
    print!("{report}");
    Ok(ok)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pushes_land_on_the_robot_files_base_and_hand() {
        let robots = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        let link = |robot: &str, at| push_link(&RobotModel::resolve(robot, &robots).unwrap(), at);
        assert_eq!(link("panda-diffdrive", PushAt::Hand), "panda_hand");
        assert_eq!(
            link("xarm6-diffdrive", PushAt::Hand),
            "xarm_gripper_base_link"
        );
        assert_eq!(link("panda-omni", PushAt::Base), "base_link");
    }
}
