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
    /// time of the 3-D view scene.png (robot, world and plan as recorded), s (default: when a world
    /// joint such as the door hinge is furthest open, else the end of the run)
    #[arg(long, value_name = "SECONDS")]
    pub scene_at: Option<f64>,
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
    if let Some(why) = &rec.truncated {
        eprintln!("warning: {}: {why}", file.display());
    }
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
    if rec.scene.is_empty() {
        if args.scene_at.is_some() {
            bail!(
                "--scene-at: {} has no 3-D scene (recording format {}, before the scene was recorded)",
                file.display(),
                rec.format
            );
        }
        return Ok(());
    }
    let path = dir.join("scene.png");
    let t = scene_time(&rec.data, args.scene_at)?;
    draw_scene_at(&rec, t, &path).with_context(|| format!("drawing {}", path.display()))?;
    say!("{}", path.display());
    Ok(())
}

/// `--scene-at`, checked against the run; by default the tick where a world joint is furthest from its
/// start (the door held open), else the last tick.
fn scene_time(d: &RunData, at: Option<f64>) -> Result<f64> {
    let (t0, t1) = (d.ticks[0].t, d.ticks[d.ticks.len() - 1].t);
    if let Some(t) = at {
        if !(t.is_finite() && t >= t0 && t <= t1) {
            bail!("--scene-at {t} is outside the run ({t0:.2} s to {t1:.2} s)");
        }
        return Ok(t);
    }
    let start: Vec<f64> = d.ticks[0].world_joints.iter().map(|(_, a)| *a).collect();
    let opened = |tick: &wbmpc_runtime::TickRecord| -> f64 {
        tick.world_joints
            .iter()
            .zip(&start)
            .map(|((_, a), s)| (a - s).abs())
            .fold(0.0, f64::max)
    };
    Ok(d.ticks
        .iter()
        .max_by(|a, b| opened(a).total_cmp(&opened(b)))
        .filter(|tick| opened(tick) > 1e-3)
        .map_or(t1, |tick| tick.t))
}

/// The 3-D view of a recording at time `t`, with the base path driven until then.
pub fn draw_scene_at(rec: &wbmpc_record::Recording, t: f64, path: &Path) -> Result<()> {
    let d = &rec.data;
    let trail: Vec<[f64; 2]> = d
        .ticks
        .iter()
        .take_while(|k| k.t <= t + 1e-9)
        .filter(|k| k.x.len() >= 2)
        .map(|k| [k.x[0], k.x[1]])
        .collect();
    let stage = d
        .ticks
        .iter()
        .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))
        .map_or("", |k| k.stage.as_str());
    let title = format!(
        "{} on {}, world '{}': t = {t:.2} s, stage '{stage}' (drawn from the recording)",
        d.info.behaviour, d.info.robot, d.info.world
    );
    wbmpc_record::scene_figure::draw_scene(&rec.scene, t, &trail, &title, path)?;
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
