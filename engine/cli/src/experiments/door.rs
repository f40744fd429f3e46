//! Fig. 7-8 / Table II: open and traverse the self-closing door (behaviours/door.rhai) in pybullet,
//! 5 runs with the robot's start pose (+-3 cm, +-3 deg), the door's placement (hinge +-2 cm, yaw +-2 deg)
//! and its initial opening angle (0..5 deg ajar; the closer shuts it in the first seconds) perturbed, seeded,
//! via a perturbed copy of the world file. Success is the door verdict (`metrics.door.success`), not just the
//! behaviour finishing. `door_runs.png`: the door angle of every run and the base paths over the collision field.
use super::{run_one, sim_word, write_outputs};
use crate::commands::run::{RunArgs, SimChoice};
use crate::paths;
use anyhow::{bail, Result};
use rand::{Rng, SeedableRng};
use serde_json::json;
use std::fmt::Write;
use std::path::Path;

pub const SEED: u64 = 2024;
/// The door starts up to this far open (degrees), drawn uniformly from [0, MAX_AJAR_DEG).
pub const MAX_AJAR_DEG: f64 = 5.0;

pub fn run(dir: &Path, sim: SimChoice, quick: bool) -> Result<bool> {
    let file = paths::project_root()?.join("behaviours/door.rhai");
    if !file.exists() {
        bail!("behaviours/door.rhai does not exist yet");
    }
    let n = if quick { 1 } else { 5 };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SEED);
    let mut runs = Vec::new();
    let mut successes = 0;
    let mut figure_runs = Vec::new();
    let mut report = String::from("# Door opening and traversing (paper Fig. 7-8, Table II)\n\n");
    writeln!(report, "`behaviours/door.rhai` on the `door` world, `{}` simulator, {n} runs; robot start perturbed by up to +-3 cm and +-3 degrees, door hinge by up to +-2 cm and +-2 degrees, and the door's initial opening angle by 0 to {MAX_AJAR_DEG} degrees ajar (its closer shuts it within about 4 s, before the EE reaches the handle; the behaviour takes its keypoints on the closed door) (seed {SEED}; run 0 is unperturbed).\n", sim_word(sim))?;
    report.push_str("| run | perturbation: robot start (x, y, theta); door hinge; door start angle | door success | duration [s] | solve median / p95 [ms] | wheel at its limit [ticks] | stages (start s) |\n|---|---|---|---|---|---|---|\n");
    for i in 0..n {
        let (dx, dy, dth) = if i == 0 {
            (0.0, 0.0, 0.0)
        } else {
            (
                rng.gen_range(-0.03..0.03),
                rng.gen_range(-0.03..0.03),
                rng.gen_range(-3f64..3.0).to_radians(),
            )
        };
        let (hx, hy, hyaw) = if i == 0 {
            (0.0, 0.0, 0.0)
        } else {
            (
                rng.gen_range(-0.02..0.02),
                rng.gen_range(-0.02..0.02),
                rng.gen_range(-2f64..2.0).to_radians(),
            )
        };
        let ajar = if i == 0 {
            0.0
        } else {
            rng.gen_range(0f64..MAX_AJAR_DEG).to_radians()
        };
        let world = perturbed_world(&dir.join("worlds"), i, hx, hy, hyaw, ajar)?;
        let args = RunArgs {
            behaviour: file.display().to_string(),
            sim,
            world: world.display().to_string(),
            start: Some(format!("{dx:.4},{dy:.4},{dth:.4}")),
            ..RunArgs::default()
        };
        let out = run_one(dir, &format!("run{i}"), args)?;
        let m = &out.metrics;
        let door_ok = m.door.as_ref().is_some_and(|d| d.success);
        successes += door_ok as usize;
        let stages: Vec<String> = m
            .stages
            .iter()
            .map(|s| format!("{} {:.1}", s.name, s.start_s))
            .collect();
        writeln!(
            report,
            "| {i} | ({dx:.3}, {dy:.3}, {:.1} deg); hinge ({hx:+.3}, {hy:+.3}) m, {:+.1} deg; {:.1} deg | {door_ok} | {:.1} | {:.2} / {:.2} | {} | {} |",
            dth.to_degrees(),
            hyaw.to_degrees(),
            ajar.to_degrees(),
            m.duration_s,
            m.solve_ms.median,
            m.solve_ms.p95,
            m.base_limit_ticks,
            stages.join(", ")
        )?;
        let mut mj = serde_json::to_value(m)?;
        mj["perturbation"] = json!({"robot_start": [dx, dy, dth], "hinge_xy_m": [hx, hy], "hinge_yaw_rad": hyaw, "door_initial_angle_rad": ajar});
        mj["door_angle"] = json!(out
            .records
            .iter()
            .step_by(10)
            .map(|t| [
                t.t,
                t.world_joints
                    .iter()
                    .find(|(n, _)| n == "door/hinge")
                    .map_or(f64::NAN, |j| j.1)
            ])
            .collect::<Vec<_>>());
        mj["base_path"] = json!(out
            .records
            .iter()
            .step_by(10)
            .map(|t| [t.x[0], t.x[1]])
            .collect::<Vec<_>>());
        figure_runs.push(super::figures::DoorRun {
            label: format!(
                "run {i} (ajar {:.1} deg){}",
                ajar.to_degrees(),
                if door_ok { "" } else { " FAILED" }
            ),
            angle_deg: super::figures::pairs(&mj["door_angle"])
                .into_iter()
                .map(|(t, a)| (t, a.to_degrees()))
                .collect(),
            base_path: super::figures::pairs(&mj["base_path"]),
        });
        runs.push(mj);
    }
    let shipped =
        wbmpc_core::world::World::load(paths::project_root()?.join("sim/worlds/door.toml"))?;
    match super::figures::door_runs(dir, &shipped, &figure_runs, &[45.0, 85.0]) {
        Ok(p) => writeln!(report, "\n![door runs]({}): the door angle of every run, and the base paths over the collision field of the unperturbed world (shaded within 0.5 m of the walls, the door frame and the closed leaf; the leaf also outlined at 45 and 85 degrees).", p.file_name().and_then(|n| n.to_str()).unwrap_or("door_runs.png"))?,
        Err(e) => eprintln!("[experiment] door: figure not written: {e:#}"),
    }
    writeln!(report, "\nSuccesses: **{successes} of {n}** (success = base fully on the far side, door closed afterwards, no unintended contact, no joint limit violated, within 60 s).")?;
    write_outputs(
        dir,
        &json!({"experiment": "door", "sim": sim_word(sim), "runs": runs, "successes": successes, "seed": SEED}),
        &report,
    )?;
    print!("{report}");
    Ok(successes == n)
}

/// A copy of sim/worlds/door.toml with the hinge moved by (dx, dy) m, the door turned by dyaw rad and
/// starting `ajar` rad open.
fn perturbed_world(
    dir: &Path,
    i: usize,
    dx: f64,
    dy: f64,
    dyaw: f64,
    ajar: f64,
) -> Result<std::path::PathBuf> {
    let src = paths::project_root()?.join("sim/worlds/door.toml");
    let mut doc: toml::Table = std::fs::read_to_string(&src)?.parse()?;
    let door = doc
        .get_mut("door")
        .and_then(|d| d.as_table_mut())
        .ok_or_else(|| anyhow::anyhow!("{}: no [door]", src.display()))?;
    // the values to perturb from the validated world (integers, short arrays etc. are its errors)
    let shipped = wbmpc_core::world::World::load(&src)?;
    let d = shipped
        .door
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("{}: no [door]", src.display()))?;
    let (x, y) = (d.hinge_xy_m.x, d.hinge_xy_m.y);
    door.insert(
        "hinge_xy_m".into(),
        toml::Value::Array(vec![(x + dx).into(), (y + dy).into()]),
    );
    door.insert("closed_yaw_rad".into(), (d.closed_yaw_rad + dyaw).into());
    door.insert("initial_angle_rad".into(), ajar.into());
    std::fs::create_dir_all(dir)?;
    let out = dir.join(format!("door_run{i}.toml"));
    std::fs::write(&out, toml::to_string(&doc)?)?;
    Ok(out)
}
