//! `wbmpc experiment <name>`: the paper's results (section IV), each reproduced by one command, against
//! the IK-WBC baseline, in pybullet by default. Every experiment run is a normal `wbmpc run` with its own
//! run folder and metrics.json under `DIR/<name>/runs/`; the experiment writes `DIR/<name>/metrics.json`
//! and `DIR/<name>/report.md`.
pub mod disturbance;
pub mod door;
pub mod door_variants;
pub mod figures;
pub mod manipulability;
pub mod transition;

use crate::commands::run::{run_until, stop_on_signals, RunArgs, SimChoice};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use wbmpc_runtime::{RunOutcome, StopRequest};

/// Set by SIGINT / SIGTERM during `wbmpc experiment`: the run in progress brakes and writes its
/// metrics.json, and the experiment ends there with exit 130 / 143 (a second signal exits at once).
static STOP: OnceLock<StopRequest> = OnceLock::new();

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExperimentName {
    /// Table I / Fig. 4: EE target at the origin from three base starts, min/mean/final manipulability
    Manipulability,
    /// Fig. 6: EE fixed, base commanded backward, priority switch to the base at 7 s: max base speed
    Transition,
    /// Fig. 5: EE holds a pose with no base reference while external pushes hit the robot
    Disturbance,
    /// Fig. 7-8 / Table II: open and traverse the self-closing door, 5 perturbed runs
    Door,
    /// all of the above
    All,
}

#[derive(clap::Args, Debug)]
pub struct ExperimentArgs {
    #[arg(value_enum)]
    pub name: ExperimentName,
    /// output folder (one subfolder per experiment)
    #[arg(long, default_value = "runs/experiments")]
    pub out: PathBuf,
    /// simulator (pybullet by default; kinematic where physics is not the point)
    #[arg(long, value_enum, default_value_t = crate::commands::run::SimChoice::Pybullet)]
    pub sim: crate::commands::run::SimChoice,
    /// shortened form for CI: one start point, fewer runs, shorter durations
    #[arg(long)]
    pub quick: bool,
    /// door only: instead of the perturbed runs, one run on each door variant (leaf 0.8-1.0 m, hinged left,
    /// moved, turned, the scene at other headings, closers 0.5x and 2x) into DIR/door-variants
    #[arg(long)]
    pub variants: bool,
    /// door only: run just this variant (repeatable; implies --variants; an unknown name lists the known ones)
    #[arg(long = "variant", value_name = "NAME")]
    pub variant: Vec<String>,
}

/// Run one experiment run into `dir/runs/<label>`; prints its command and its result (and the run prints
/// its own progress lines).
pub fn run_one(dir: &Path, label: &str, mut args: RunArgs) -> Result<RunOutcome> {
    let out = dir.join("runs").join(label);
    args.out = Some(out.clone());
    // metrics, figures and the report are the experiment's record; an MCAP per run would be ~50 MB/min
    args.no_record = true;
    eprintln!(
        "[experiment] {label}: {} on {} ({} sim, world {}, start {})",
        args.behaviour,
        args.controller.as_str(),
        sim_word(args.sim),
        args.world,
        args.start.as_deref().unwrap_or("the world's")
    );
    let stop = STOP.get().cloned();
    let (outcome, _) = run_until(&args, stop.clone(), true)
        .with_context(|| format!("experiment run '{label}'"))?;
    if let Some(signal) = stop.as_ref().and_then(StopRequest::requested) {
        return Err(crate::exit::Interrupted {
            signal,
            what: format!(
                "the experiment (run '{label}'; its metrics.json is in {}, the experiment's report is not written)",
                out.display()
            ),
        }
        .into());
    }
    let model = crate::commands::model::load_robot(&args.robot)?;
    let info = wbmpc_record::RunInfo {
        robot: model.name().to_string(),
        behaviour: outcome.metrics.behaviour.clone(),
        sim: outcome.metrics.sim.clone(),
        world: outcome.metrics.world.clone(),
        tick_s: 0.01,
        knot_dt_s: 0.1,
        n_knots: args.horizon + 1,
        state_names: model.state_names(),
        control_names: model.control_names(),
        task_names: outcome.task_names.clone(),
    };
    if let Err(e) =
        crate::commands::plot::plot_outcome(&outcome, info, &out, wbmpc_record::PlotFormat::Png)
    {
        eprintln!("[experiment] {label}: figures not written: {e:#}");
    }
    let m = &outcome.metrics;
    eprintln!(
        "[experiment] {label}: {} in {:.1} s sim time ({:.1}x real time)",
        if m.success { "success" } else { "FAILED" },
        m.duration_s,
        m.realtime_factor
    );
    Ok(outcome)
}

pub fn sim_word(sim: SimChoice) -> String {
    match sim {
        SimChoice::Kinematic => "kinematic".into(),
        SimChoice::Pybullet => "pybullet".into(),
    }
}

pub fn write_outputs(dir: &Path, metrics: &serde_json::Value, report: &str) -> Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(
        dir.join("metrics.json"),
        serde_json::to_string_pretty(metrics)?,
    )?;
    std::fs::write(dir.join("report.md"), report)?;
    eprintln!(
        "[experiment] wrote {}/metrics.json and report.md",
        dir.display()
    );
    Ok(())
}

pub fn run(args: &ExperimentArgs) -> Result<bool> {
    if STOP.get().is_none() {
        let _ = STOP.set(stop_on_signals()?);
    }
    let names = match args.name {
        ExperimentName::All => vec![
            ExperimentName::Manipulability,
            ExperimentName::Transition,
            ExperimentName::Disturbance,
            ExperimentName::Door,
        ],
        n => vec![n],
    };
    let variants = args.variants || !args.variant.is_empty();
    if variants {
        if args.name != ExperimentName::Door {
            anyhow::bail!("--variants and --variant are options of `wbmpc experiment door`");
        }
        return door_variants::run(&args.out.join("door-variants"), args.sim, &args.variant);
    }
    let mut ok = true;
    for n in names {
        let r = match n {
            ExperimentName::Manipulability => {
                manipulability::run(&args.out.join("manipulability"), args.sim, args.quick)?
            }
            ExperimentName::Transition => {
                transition::run(&args.out.join("transition"), args.sim, args.quick)?
            }
            ExperimentName::Disturbance => {
                disturbance::run(&args.out.join("disturbance"), args.sim, args.quick)?
            }
            ExperimentName::Door => door::run(&args.out.join("door"), args.sim, args.quick)?,
            ExperimentName::All => unreachable!(),
        };
        ok &= r;
    }
    Ok(ok)
}
