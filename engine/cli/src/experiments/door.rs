//! Fig. 7-8 / Table II: open and traverse the self-closing door (behaviours/door.rhai) in pybullet,
//! 5 runs with the robot's start pose perturbed (seeded) by a few centimetres and degrees.
use super::{run_one, sim_word, write_outputs};
use crate::commands::run::SimChoice;
use crate::paths;
use anyhow::{bail, Result};
use rand::{Rng, SeedableRng};
use serde_json::json;
use std::fmt::Write;
use std::path::Path;

pub const SEED: u64 = 2024;

pub fn run(dir: &Path, sim: SimChoice, quick: bool) -> Result<bool> {
    let file = paths::project_root()?.join("behaviours/door.rhai");
    if !file.exists() {
        bail!("behaviours/door.rhai does not exist yet");
    }
    let n = if quick { 1 } else { 5 };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SEED);
    let mut runs = Vec::new();
    let mut successes = 0;
    let mut report = String::from("# Door opening and traversing (paper Fig. 7-8, Table II)\n\n");
    writeln!(report, "`behaviours/door.rhai` on the `door` world, `{}` simulator, {n} runs; start pose perturbed by up to +-3 cm and +-3 degrees (seed {SEED}).\n", sim_word(sim))?;
    report.push_str("| run | start (x, y, theta) | success | duration [s] | stages (start s) |\n|---|---|---|---|---|\n");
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
        let start = format!("--start={dx:.4},{dy:.4},{dth:.4}");
        let out = run_one(
            dir,
            &format!("run{i}"),
            vec![
                file.display().to_string(),
                "--sim".into(),
                sim_word(sim),
                "--world".into(),
                "door".into(),
                start.clone(),
            ],
        )?;
        let m = &out.metrics;
        successes += m.success as usize;
        let stages: Vec<String> = m
            .stages
            .iter()
            .map(|s| format!("{} {:.1}", s.name, s.start_s))
            .collect();
        writeln!(
            report,
            "| {i} | ({dx:.3}, {dy:.3}, {:.1} deg) | {} | {:.1} | {} |",
            dth.to_degrees(),
            m.success,
            m.duration_s,
            stages.join(", ")
        )?;
        let mut mj = serde_json::to_value(m)?;
        mj["door_angle"] = json!(out
            .samples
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
            .samples
            .iter()
            .step_by(10)
            .map(|t| [t.x[0], t.x[1]])
            .collect::<Vec<_>>());
        runs.push(mj);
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
