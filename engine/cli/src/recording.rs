//! Recording a `wbmpc run`: the MCAP recorder, the progress bar (and the tracing writer that prints log
//! lines above it), the chase-camera video backend.
use crate::camera::CameraSim;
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
                    std::fs::create_dir_all(dir).map_err(|e| {
                        crate::exit::io_error(format!("cannot create {}", dir.display()), e)
                    })?;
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
        if self.ticks.is_multiple_of(10) && !self.progress.is_hidden() {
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
