//! `wbmpc plot <run dir | file.mcap>`: render a run's standard figures (the figure code is in
//! wbmpc-record), also of runs held in memory (the experiment reports).

/// println! that stops quietly when stdout is closed (`wbmpc replay ... | head`) instead of panicking.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use wbmpc_record::{PlotFormat, RunData, RunInfo};
use wbmpc_runtime::RunOutcome;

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

/// A finished run as wbmpc-record's `RunData` (for `plot_outcome` and the reports).
pub fn run_data(outcome: &RunOutcome, info: RunInfo) -> RunData {
    RunData {
        info,
        ticks: outcome.records.clone(),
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
