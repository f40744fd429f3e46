//! Fig. 7-8 / Table II: open and traverse the self-closing door (behaviours/door.rhai) in pybullet,
//! 5 runs: run 0 on the shipped world, runs 1-4 on successive draws (one stream, seed 2024) of the
//! world's `[perturb]` table (robot start +-3 cm, +-3 deg; hinge +-2 cm, yaw +-2 deg; 0..5 deg ajar, which
//! the closer shuts in the first seconds), each a perturbed copy of the world file in `DIR/worlds/`. Success is the door verdict (`metrics.door.success`), not just the
//! behaviour finishing. `door_runs.png`: the door angle of every run and the base paths over the collision field.
use super::{run_one, sim_word, write_outputs};
use crate::commands::run::{RunArgs, SimChoice};
use crate::paths;
use anyhow::{bail, Result};
use rand::SeedableRng;
use serde_json::json;
use std::fmt::Write;
use std::path::Path;

pub const SEED: u64 = 2024;

pub fn run(dir: &Path, sim: SimChoice, quick: bool) -> Result<bool> {
    let file = paths::project_root()?.join("behaviours/door.rhai");
    if !file.exists() {
        bail!("behaviours/door.rhai does not exist yet");
    }
    let n: usize = if quick { 1 } else { 5 };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SEED);
    let mut runs = Vec::new();
    let mut successes = 0;
    let mut figure_runs = Vec::new();
    let mut report = String::from("# Door opening and traversing (paper Fig. 7-8, Table II)\n\n");
    let shipped =
        wbmpc_core::world::World::load(paths::project_root()?.join("sim/worlds/door.toml"))?;
    let ranges: Vec<String> = shipped
        .perturb
        .ranges()
        .iter()
        .map(|r| format!("{} [{}, {})", r.field, r.lo, r.hi))
        .collect();
    writeln!(report, "`behaviours/door.rhai` on the `door` world, `{}` simulator, {n} runs; runs 1-{} on successive draws (one ChaCha8 stream, seed {SEED}) of the world's `[perturb]` offsets (m, rad): {} (the closer shuts an ajar door within about 4 s, before the EE reaches the handle, and the behaviour takes its keypoints on the closed door); run 0 is unperturbed.\n", sim_word(sim), n.saturating_sub(1), ranges.join(", "))?;
    report.push_str("| run | perturbation: robot start (x, y, theta); door hinge; door start angle | door success | duration [s] | solve median / p95 [ms] | wheel at its limit [ticks] | stages (start s) |\n|---|---|---|---|---|---|---|\n");
    std::fs::create_dir_all(dir.join("worlds"))?;
    for i in 0..n {
        // run 0 on the shipped world, the others on the next draw of the world's [perturb] table
        let (world, perturbation) = if i == 0 {
            (shipped.path.clone(), None)
        } else {
            let draw = shipped.perturb.draw(&mut rng);
            let file = dir.join("worlds").join(format!("door_run{i}.toml"));
            let (_, record) = shipped.perturbed(&draw, &file)?;
            (file, Some(record))
        };
        let offset = |field: &str| {
            perturbation
                .as_ref()
                .and_then(|p| p.offsets.get(field).copied())
                .unwrap_or(0.0)
        };
        let (dx, dy, dth) = (
            offset("robot_start.xy_m[0]"),
            offset("robot_start.xy_m[1]"),
            offset("robot_start.yaw_rad"),
        );
        let (hx, hy, hyaw) = (
            offset("door.hinge_xy_m[0]"),
            offset("door.hinge_xy_m[1]"),
            offset("door.closed_yaw_rad"),
        );
        let ajar = offset("door.initial_angle_rad");
        let args = RunArgs {
            behaviour: file.display().to_string(),
            sim,
            world: world.display().to_string(),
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
        mj["perturbation"] = json!({"robot_start": [dx, dy, dth], "hinge_xy_m": [hx, hy], "hinge_yaw_rad": hyaw, "door_initial_angle_rad": ajar, "drawn": perturbation});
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
