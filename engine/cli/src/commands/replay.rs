//! `wbmpc replay <file.mcap>`: the stage timeline, status counts and summary metrics of a recording, read
//! back with the mcap crate, and optionally its figures again (`--plots DIR`). Also the glue that records a
//! `wbmpc run` (MCAP recorder, progress bar, chase-camera video), used by commands::run.

/// println! that stops quietly when stdout is closed (`wbmpc replay ... | head`) instead of panicking.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}
use crate::camera::CameraSim;
use crate::commands::plot::{resolve_recording, FormatChoice};
use crate::commands::run::{RunArgs, SimChoice};
use crate::paths;
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use wbmpc_core::model::RobotModel;
use wbmpc_core::world::World;
use wbmpc_record::video::VideoSink;
use wbmpc_record::{RecordStats, Recorder, RecorderOptions, RunInfo};
use wbmpc_runtime::{RunMetrics, TickRecord};
use wbmpc_sim::SimBackend;

#[derive(clap::Args, Debug, Clone)]
pub struct ReplayArgs {
    /// an .mcap recording (or a run folder with run.mcap)
    pub file: PathBuf,
    /// re-render the figures from the recording into this folder
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// image format for --plots
    #[arg(long, value_enum, default_value_t = FormatChoice::Png)]
    pub format: FormatChoice,
    /// re-render the run's video from the camera frames in the recording (runs made with --video)
    #[arg(long, value_name = "FILE.gif")]
    pub gif: Option<PathBuf>,
}

fn fmt_num(v: &serde_json::Value, key: &str) -> String {
    v.pointer(key)
        .and_then(|x| x.as_f64())
        .map_or_else(|| "-".into(), |x| format!("{x:.4}"))
}

pub fn run(args: &ReplayArgs) -> Result<()> {
    let file = resolve_recording(&args.file)?;
    let rec = wbmpc_record::read_mcap(&file)?;
    let d = &rec.data;
    let i = &d.info;
    let (t0, t1) = (d.ticks[0].t, d.ticks[d.ticks.len() - 1].t);
    say!(
        "{}: {} on robot {} ({} sim, world '{}'), {} ticks from {t0:.2} s to {t1:.2} s",
        file.display(),
        i.behaviour,
        i.robot,
        i.sim,
        i.world,
        d.ticks.len()
    );
    say!("channels:");
    for c in &rec.channels {
        say!(
            "  {:<22} {:<26} {:>7} messages",
            c.topic,
            c.schema,
            c.messages
        );
    }
    say!("stage timeline:");
    for s in d.stages() {
        let version = d
            .ticks
            .iter()
            .find(|t| t.t >= s.start_s && t.stage == s.name)
            .map(|t| t.plan_version.as_str())
            .unwrap_or("");
        say!(
            "  {:>8.2} s - {:>8.2} s  ({:>6.2} s)  {}{}",
            s.start_s,
            s.end_s,
            s.end_s - s.start_s,
            if s.name.is_empty() { "(none)" } else { &s.name },
            if version.is_empty() {
                String::new()
            } else {
                format!("  plan {version}")
            }
        );
    }
    say!("status counts (QP status / controller mode):");
    for (status, mode, n) in d.status_counts() {
        say!("  {status:<24} {mode:<10} {n:>7}");
    }
    // the same statistics as the run's metrics.json
    let solve: Vec<f64> = d
        .ticks
        .iter()
        .map(|t| t.solve_ms)
        .filter(|v| v.is_finite())
        .collect();
    let solve = wbmpc_runtime::metrics::summarize(&solve);
    let err: Vec<f64> = d
        .ticks
        .iter()
        .filter_map(|t| {
            t.ee_reference.map(|r| {
                ((t.ee_position[0] - r[0]).powi(2)
                    + (t.ee_position[1] - r[1]).powi(2)
                    + (t.ee_position[2] - r[2]).powi(2))
                .sqrt()
            })
        })
        .collect();
    say!("summary (from the recorded ticks):");
    say!(
        "  solve ms median {:.3} p95 {:.3} max {:.3}; EE error final {} m, max {} m",
        solve.median,
        solve.p95,
        solve.max,
        err.last().map_or("-".into(), |e| format!("{e:.4}")),
        err.iter()
            .copied()
            .reduce(f64::max)
            .map_or("-".into(), |e| format!("{e:.4}")),
    );
    say!(
        "  manipulability min {:.4}, base speed max {:.3} m/s, min clearance {:.3} m",
        d.ticks
            .iter()
            .map(|t| t.manipulability)
            .fold(f64::INFINITY, f64::min),
        d.ticks.iter().map(|t| t.base_speed_mps).fold(0.0, f64::max),
        d.ticks
            .iter()
            .map(|t| t.clearance_m)
            .fold(f64::INFINITY, f64::min),
    );
    if let Some(m) = &d.metrics {
        say!(
            "run metrics: success {}, end {}, duration {} s, solver failures {}, EE error final {} m",
            m["success"],
            m["end_reason"],
            fmt_num(m, "/duration_s"),
            m["solver_failures"],
            fmt_num(m, "/ee_position_error_m/final")
        );
    } else {
        say!("run metrics: none (the recording ended without a summary: did the run stop early?)");
    }
    if let Some(r) = &rec.recorder {
        say!(
            "recorder: {} ticks offered, {} recorded, {} dropped",
            r["ticks_offered"],
            r["ticks_recorded"],
            r["ticks_dropped"]
        );
    }
    if !rec.diagnostics.is_empty() {
        say!("diagnostics ({}):", rec.diagnostics.len());
        for x in rec.diagnostics.iter().take(20) {
            say!("  {:>8.2} s  [{}] {}", x.t, x.level.as_str(), x.message);
        }
    }
    if let Some(dir) = &args.plots {
        for f in wbmpc_record::plot_run(d, dir, args.format.into())? {
            say!("{}", f.display());
        }
    }
    if let Some(path) = &args.gif {
        if rec.images.is_empty() {
            bail!(
                "{} has no camera frames (/camera/chase): record the run with --sim pybullet --video",
                file.display()
            );
        }
        let dt = if rec.images.len() > 1 {
            (rec.images[rec.images.len() - 1].0 - rec.images[0].0) / (rec.images.len() - 1) as f64
        } else {
            0.1
        };
        let mut gif =
            wbmpc_record::video::GifWriter::create(path, (dt * 100.0).round().max(1.0) as u16)?;
        for (t, png) in &rec.images {
            let (w, h, rgb) = wbmpc_record::video::decode_png(png)
                .map_err(|e| anyhow::anyhow!("camera frame at t = {t:.2} s: {e}"))?;
            gif.add(w as u16, h as u16, &rgb)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        }
        let n = gif
            .finish()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        say!("{} ({n} frames from the recording)", path.display());
    }
    Ok(())
}

// ---- recording a run (used by `wbmpc run`)

/// The progress bar on screen, if any: log lines are printed above it instead of through it.
static ACTIVE_BAR: std::sync::Mutex<Option<ProgressBar>> = std::sync::Mutex::new(None);

/// The tracing writer of `wbmpc`: stderr, with the progress bar (if any) moved out of the way per line.
pub struct LogWriter;

/// One log event, written to stderr when dropped.
pub struct LogLine(Vec<u8>);

impl std::io::Write for LogLine {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for LogLine {
    fn drop(&mut self) {
        use std::io::Write;
        let write = || {
            let _ = std::io::stderr().write_all(&self.0);
        };
        match ACTIVE_BAR.lock().ok().and_then(|b| b.clone()) {
            Some(bar) => bar.suspend(write),
            None => write(),
        }
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for LogWriter {
    type Writer = LogLine;
    fn make_writer(&'a self) -> LogLine {
        LogLine(Vec::new())
    }
}

/// The recorder, progress bar and counters of one `wbmpc run`.
pub struct RunRecording {
    recorder: Option<Recorder>,
    progress: ProgressBar,
    wall: Instant,
    failures: usize,
    ticks: u64,
}

/// Where `wbmpc run` records: --record FILE, else run.mcap in the run folder; None with --no-record.
pub fn record_path(args: &RunArgs, out_dir: &Path) -> Option<PathBuf> {
    if args.no_record {
        return None;
    }
    Some(
        args.record
            .clone()
            .unwrap_or_else(|| out_dir.join("run.mcap")),
    )
}

impl RunRecording {
    /// `options` as given, except for two testing knobs from the environment: WBMPC_RECORDER_CAPACITY
    /// (ticks the channel holds) and WBMPC_RECORDER_DELAY_MS (the logging thread sleeps after every message).
    pub fn start(
        path: Option<&Path>,
        model: Arc<RobotModel>,
        info: RunInfo,
        max_duration_s: f64,
        mut options: RecorderOptions,
    ) -> Result<RunRecording> {
        let knob = |name: &str| -> Result<Option<u64>> {
            match std::env::var(name) {
                Ok(v) => v
                    .trim()
                    .parse::<u64>()
                    .map(Some)
                    .with_context(|| format!("{name}={v:?} is not a whole number")),
                Err(_) => Ok(None),
            }
        };
        if let Some(c) = knob("WBMPC_RECORDER_CAPACITY")? {
            options.capacity = c.max(1) as usize;
        }
        if let Some(ms) = knob("WBMPC_RECORDER_DELAY_MS")? {
            options.consumer_delay = Some(std::time::Duration::from_millis(ms));
        }
        let recorder = match path {
            Some(p) => {
                if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("cannot create {}", dir.display()))?;
                }
                Some(Recorder::create(p, model, info, options)?)
            }
            None => None,
        };
        let progress = if std::io::stdout().is_terminal() {
            let pb = ProgressBar::with_draw_target(
                Some((max_duration_s * 100.0).round() as u64),
                ProgressDrawTarget::stderr_with_hz(5),
            );
            if let Ok(style) = ProgressStyle::with_template("{bar:30} {msg}") {
                pb.set_style(style);
            }
            pb
        } else {
            ProgressBar::hidden()
        };
        if !progress.is_hidden() {
            if let Ok(mut b) = ACTIVE_BAR.lock() {
                *b = Some(progress.clone());
            }
        }
        Ok(RunRecording {
            recorder,
            progress,
            wall: Instant::now(),
            failures: 0,
            ticks: 0,
        })
    }

    /// Called by the loop after every tick: never waits.
    pub fn on_tick(&mut self, s: &TickRecord) {
        self.ticks += 1;
        if s.mode != wbmpc_core::solver::ControlMode::Tracking {
            self.failures += 1;
        }
        if let Some(r) = self.recorder.as_mut() {
            r.record_with(|t| t.clone_from(s));
        }
        if self.ticks % 10 == 0 && !self.progress.is_hidden() {
            let wall = self.wall.elapsed().as_secs_f64();
            self.progress.set_position((s.t * 100.0).round() as u64);
            self.progress.set_message(format!(
                "sim {:.1} s / wall {:.1} s ({:.1}x) | stage {} | solver failures {}{}",
                s.t,
                wall,
                if wall > 0.0 { s.t / wall } else { 0.0 },
                if s.stage.is_empty() { "-" } else { &s.stage },
                self.failures,
                self.recorder
                    .as_ref()
                    .filter(|r| r.ticks_dropped() > 0)
                    .map_or(String::new(), |r| format!(
                        " | recorder dropped {}",
                        r.ticks_dropped()
                    ))
            ));
        }
    }

    /// Where camera frames go into the recording (None with --no-record).
    pub fn image_sink(&self) -> Option<wbmpc_record::ImageSink> {
        self.recorder.as_ref().and_then(|r| r.image_sink())
    }

    /// Close the progress bar and the recording (with the run's metrics as its summary).
    pub fn finish(self, metrics: &RunMetrics) -> Result<Option<RecordStats>> {
        if let Ok(mut b) = ACTIVE_BAR.lock() {
            *b = None;
        }
        self.progress.finish_and_clear();
        match self.recorder {
            Some(r) => Ok(Some(r.finish(serde_json::to_value(metrics).ok())?)),
            None => Ok(None),
        }
    }
}

/// The pybullet simulator with the chase camera feeding `sink` (for `wbmpc run --video`).
pub fn video_sim(
    args: &RunArgs,
    model: &Arc<RobotModel>,
    world: &World,
    sink: &VideoSink,
) -> Result<Box<dyn SimBackend>> {
    if args.sim != SimChoice::Pybullet {
        bail!("--video needs --sim pybullet (the kinematic simulator has no renderer)");
    }
    let root = paths::project_root()?;
    let config = wbmpc_sim::pybullet::PybulletConfig::new(root.join("sim"), &world.path)
        .gui(args.gui)
        .realtime(args.realtime);
    let sim = wbmpc_sim::pybullet::PybulletSim::start(model.clone(), &config)?;
    // one frame every `every` ticks of 10 ms gives video_fps frames per second of sim time
    let every = (100.0 / args.video_fps.clamp(1.0, 50.0)).round() as usize;
    Ok(Box::new(CameraSim::new(sim, sink.clone(), every, 320, 240)))
}
