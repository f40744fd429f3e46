//! Video of a run: `CameraSim` wraps the pybullet backend and, every N steps, asks it for a chase-camera
//! TinyRenderer frame after the step (outside the solver's timing; it slows the loop's wall time only);
//! a `VideoSink` hands the frames to an encoder thread that writes an animated GIF.
use crate::RecordError;
use nalgebra::DVector;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use wbmpc_sim::{Command, MeasuredState, PybulletSim, SimBackend, SimError};

/// What a finished video holds.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct VideoStats {
    pub path: PathBuf,
    pub frames: u64,
    /// frames the camera failed to render (the run goes on)
    pub camera_errors: u64,
    /// mean TinyRenderer time per frame, ms
    pub render_ms_mean: f64,
    pub bytes: u64,
}

struct Frame {
    width: u16,
    height: u16,
    rgb: Vec<u8>,
}

#[derive(Default)]
struct SinkState {
    tx: Option<SyncSender<Frame>>,
    handle: Option<JoinHandle<Result<u64, String>>>,
    path: PathBuf,
    camera_errors: u64,
    render_ms_sum: f64,
    renders: u64,
}

/// Where camera frames go. Create it first, hand it to `CameraSim`, `start` it once the output path is
/// known (before the run), `finish` it after the simulator is dropped.
#[derive(Clone, Default)]
pub struct VideoSink {
    state: Arc<Mutex<SinkState>>,
    frame_delay_cs: u16,
}

impl VideoSink {
    /// `fps`: frames per second of simulated time (the GIF plays at that rate, i.e. in sim time)
    pub fn new(fps: f64) -> Self {
        VideoSink {
            state: Arc::default(),
            frame_delay_cs: (100.0 / fps.clamp(1.0, 50.0)).round() as u16,
        }
    }

    /// Open `path` and start the encoder thread.
    pub fn start(&self, path: &Path) -> Result<(), RecordError> {
        let file = File::create(path).map_err(|e| RecordError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let (tx, rx) = mpsc::sync_channel::<Frame>(16);
        let delay = self.frame_delay_cs;
        let handle = std::thread::Builder::new()
            .name("wbmpc-video".into())
            .spawn(move || -> Result<u64, String> {
                let mut out = Some(BufWriter::new(file));
                let mut encoder: Option<gif::Encoder<BufWriter<File>>> = None;
                let mut n = 0;
                for f in rx.iter() {
                    if let Some(w) = out.take() {
                        let mut enc = gif::Encoder::new(w, f.width, f.height, &[])
                            .map_err(|e| e.to_string())?;
                        enc.set_repeat(gif::Repeat::Infinite)
                            .map_err(|e| e.to_string())?;
                        encoder = Some(enc);
                    }
                    let mut frame = gif::Frame::from_rgb_speed(f.width, f.height, &f.rgb, 10);
                    frame.delay = delay;
                    if let Some(enc) = encoder.as_mut() {
                        enc.write_frame(&frame).map_err(|e| e.to_string())?;
                    }
                    n += 1;
                }
                if let Some(enc) = encoder {
                    let mut w = enc.into_inner().map_err(|e| e.to_string())?;
                    std::io::Write::flush(&mut w).map_err(|e| e.to_string())?;
                }
                Ok(n)
            })
            .map_err(|e| RecordError::Thread(e.to_string()))?;
        let mut s = self
            .state
            .lock()
            .map_err(|_| RecordError::Thread("video sink poisoned".into()))?;
        s.tx = Some(tx);
        s.handle = Some(handle);
        s.path = path.to_path_buf();
        Ok(())
    }

    fn push(&self, width: u32, height: u32, rgb: Vec<u8>, render_ms: f64) {
        let Ok(mut s) = self.state.lock() else { return };
        s.render_ms_sum += render_ms;
        s.renders += 1;
        if let Some(tx) = &s.tx {
            // blocking: a frame costs ~46 ms to render, the encoder keeps up; never drop video frames
            let _ = tx.send(Frame {
                width: width as u16,
                height: height as u16,
                rgb,
            });
        }
    }

    fn camera_error(&self) {
        if let Ok(mut s) = self.state.lock() {
            s.camera_errors += 1;
        }
    }

    /// Close the GIF and wait for the encoder. Drop the simulator first (it holds frames in flight).
    pub fn finish(&self) -> Result<VideoStats, RecordError> {
        let mut s = self
            .state
            .lock()
            .map_err(|_| RecordError::Thread("video sink poisoned".into()))?;
        s.tx = None;
        let Some(handle) = s.handle.take() else {
            return Err(RecordError::Thread("video was never started".into()));
        };
        let frames = handle
            .join()
            .map_err(|_| RecordError::Thread("video encoder panicked".into()))?
            .map_err(|m| RecordError::Write {
                path: s.path.clone(),
                message: m,
            })?;
        Ok(VideoStats {
            path: s.path.clone(),
            frames,
            camera_errors: s.camera_errors,
            render_ms_mean: if s.renders > 0 {
                s.render_ms_sum / s.renders as f64
            } else {
                f64::NAN
            },
            bytes: std::fs::metadata(&s.path).map(|m| m.len()).unwrap_or(0),
        })
    }
}

/// The pybullet backend with a chase camera: a frame after reset and after every `every_steps`-th step.
pub struct CameraSim {
    inner: PybulletSim,
    sink: VideoSink,
    every_steps: usize,
    steps: usize,
    width: u32,
    height: u32,
}

impl CameraSim {
    pub fn new(
        inner: PybulletSim,
        sink: VideoSink,
        every_steps: usize,
        width: u32,
        height: u32,
    ) -> Self {
        CameraSim {
            inner,
            sink,
            every_steps: every_steps.max(1),
            steps: 0,
            width,
            height,
        }
    }

    fn capture(&mut self) {
        match self.inner.camera(self.width, self.height) {
            Ok(f) => self.sink.push(f.width, f.height, f.rgb, f.render_ms),
            Err(e) => {
                tracing::warn!("video frame: {e}");
                self.sink.camera_error();
            }
        }
    }
}

impl SimBackend for CameraSim {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn reset(&mut self, x0: &DVector<f64>) -> Result<MeasuredState, SimError> {
        let m = self.inner.reset(x0)?;
        self.steps = 0;
        self.capture();
        Ok(m)
    }
    fn step(&mut self, cmd: &Command, dt: f64) -> Result<MeasuredState, SimError> {
        let m = self.inner.step(cmd, dt)?;
        self.steps += 1;
        if self.steps % self.every_steps == 0 {
            self.capture();
        }
        Ok(m)
    }
    fn apply_force(
        &mut self,
        link: &str,
        force_n: [f64; 3],
        duration_s: f64,
    ) -> Result<bool, SimError> {
        self.inner.apply_force(link, force_n, duration_s)
    }
}
