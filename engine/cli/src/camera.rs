//! `CameraSim`: the pybullet backend with a chase camera for `wbmpc run --video`: every N steps it asks
//! pybullet for a TinyRenderer frame after the step (outside the solver's timing; it slows the loop's
//! wall time only) and hands it to the run's `VideoSink`.
use nalgebra::DVector;
use wbmpc_record::video::VideoSink;
use wbmpc_sim::{Command, Measurement, PybulletSim, SimBackend, SimError};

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

    fn capture(&mut self, t: f64) {
        match self.inner.camera(self.width, self.height) {
            Ok(f) => self.sink.push(t, f.width, f.height, f.rgb, f.render_ms),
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
    fn reset(&mut self, x0: &DVector<f64>) -> Result<Measurement, SimError> {
        let m = self.inner.reset(x0)?;
        self.steps = 0;
        self.capture(m.t);
        Ok(m)
    }
    fn step(&mut self, cmd: &Command, dt: f64) -> Result<Measurement, SimError> {
        let m = self.inner.step(cmd, dt)?;
        self.steps += 1;
        if self.steps.is_multiple_of(self.every_steps) {
            self.capture(m.t);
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
