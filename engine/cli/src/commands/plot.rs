//! `wbmpc plot <run dir | file.mcap>`: render a run's standard figures (the figure code is in
//! wbmpc-record). Also the bridge from the run loop's `TickSample`s to wbmpc-record's `RunData`, so the
//! experiment reports can draw the same figures from runs held in memory.

/// println! that stops quietly when stdout is closed (`wbmpc replay ... | head`) instead of panicking.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}
use crate::run::{RunOutcome, TickSample};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use wbmpc_record::{PlotFormat, RunData, RunInfo, Tick};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum FormatChoice {
    #[default]
    Png,
    Svg,
}

impl From<FormatChoice> for PlotFormat {
    fn from(f: FormatChoice) -> Self {
        match f {
            FormatChoice::Png => PlotFormat::Png,
            FormatChoice::Svg => PlotFormat::Svg,
        }
    }
}

#[derive(clap::Args, Debug, Clone)]
pub struct PlotArgs {
    /// a run folder (with run.mcap) or an .mcap recording
    pub input: PathBuf,
    /// folder for the figures (default: <run folder>/plots)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// image format
    #[arg(long, value_enum, default_value_t = FormatChoice::Png)]
    pub format: FormatChoice,
}

/// The recording a `plot`/`replay` argument names: the file itself, or run.mcap inside a run folder.
pub fn resolve_recording(input: &Path) -> Result<PathBuf> {
    if input.is_dir() {
        let p = input.join("run.mcap");
        if !p.exists() {
            bail!(
                "no recording in run folder {} (run.mcap is missing; was the run made with --no-record?)",
                input.display()
            );
        }
        return Ok(p);
    }
    if !input.exists() {
        bail!(
            "{} does not exist (expected a run folder or an .mcap file)",
            input.display()
        );
    }
    if input.extension().is_none_or(|e| e != "mcap") {
        bail!("{} is not an .mcap recording", input.display());
    }
    Ok(input.to_path_buf())
}

pub fn run(args: &PlotArgs) -> Result<()> {
    let file = resolve_recording(&args.input)?;
    let rec = wbmpc_record::read_mcap(&file)?;
    let dir = match &args.out {
        Some(d) => d.clone(),
        None => file
            .parent()
            .map_or_else(|| PathBuf::from("plots"), |p| p.join("plots")),
    };
    let files = wbmpc_record::plot_run(&rec.data, &dir, args.format.into())
        .with_context(|| format!("plotting {}", file.display()))?;
    for f in files {
        say!("{}", f.display());
    }
    Ok(())
}

/// Copy a tick of the run loop into a wbmpc-record tick, reusing its buffers (no allocation once they
/// have grown to the run's sizes).
pub fn fill_tick(t: &mut Tick, s: &TickSample) {
    use std::fmt::Write as _;
    t.t = s.t;
    t.x.clone_from(&s.x);
    t.u.clone_from(&s.u);
    t.ee_position = s.ee_position;
    t.ee_reference = s.ee_reference;
    t.manipulability = s.manipulability;
    t.base_speed_mps = s.base_speed_mps;
    t.clearance_m = s.clearance_m;
    t.solve_ms = s.solve_ms;
    t.qp_iterations = s.qp_iterations;
    t.lm_damping = s.lm_damping;
    t.status.clone_from(&s.status);
    t.mode.clear();
    let _ = write!(t.mode, "{:?}", s.mode);
    t.mode.make_ascii_lowercase();
    t.stage.clone_from(&s.stage);
    t.plan_version.clone_from(&s.plan_version);
    // element by element: a tuple's clone_from would reallocate its String
    t.world_joints.truncate(s.world_joints.len());
    for (i, (name, angle)) in s.world_joints.iter().enumerate() {
        match t.world_joints.get_mut(i) {
            Some(slot) => {
                slot.0.clone_from(name);
                slot.1 = *angle;
            }
            None => t.world_joints.push((name.clone(), *angle)),
        }
    }
    t.weights.clone_from(&s.weights);
    t.task_costs.clone_from(&s.task_costs);
    t.predicted_x.clone_from(&s.predicted_x);
    t.diagnostics.clone_from(&s.diagnostics);
    t.base_reference = s.base_reference;
}

/// One tick of the run loop as wbmpc-record holds it.
pub fn tick_from_sample(s: &TickSample) -> Tick {
    Tick {
        t: s.t,
        x: s.x.clone(),
        u: s.u.clone(),
        ee_position: s.ee_position,
        ee_reference: s.ee_reference,
        manipulability: s.manipulability,
        base_speed_mps: s.base_speed_mps,
        clearance_m: s.clearance_m,
        solve_ms: s.solve_ms,
        qp_iterations: s.qp_iterations,
        lm_damping: s.lm_damping,
        status: s.status.clone(),
        mode: format!("{:?}", s.mode).to_lowercase(),
        stage: s.stage.clone(),
        plan_version: s.plan_version.clone(),
        world_joints: s.world_joints.clone(),
        weights: s.weights.clone(),
        task_costs: s.task_costs.clone(),
        predicted_x: s.predicted_x.clone(),
        diagnostics: s.diagnostics.clone(),
        base_reference: s.base_reference,
    }
}

/// A finished run as wbmpc-record's `RunData` (for `plot_outcome` and the reports).
pub fn run_data(outcome: &RunOutcome, info: RunInfo) -> RunData {
    RunData {
        info,
        ticks: outcome.samples.iter().map(tick_from_sample).collect(),
        metrics: serde_json::to_value(&outcome.metrics).ok(),
    }
}

/// Draw the standard figures of an in-memory run into `dir`.
pub fn plot_outcome(
    outcome: &RunOutcome,
    info: RunInfo,
    dir: &Path,
    format: PlotFormat,
) -> Result<Vec<PathBuf>> {
    Ok(wbmpc_record::plot_run(
        &run_data(outcome, info),
        dir,
        format,
    )?)
}
