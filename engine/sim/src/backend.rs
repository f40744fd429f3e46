//! `SimBackend`: the interface between the runtime's loop and a robot, simulated or real. The command and
//! measurement types are the core's (`wbmpc_core::{Command, Measurement}`), shared by every host.
use nalgebra::DVector;

pub use wbmpc_core::{Command, Contact, GripperCommand, GripperState, Measurement};

/// The former name of [`Measurement`] (the same type).
pub type MeasuredState = Measurement;

/// Why a backend could not step. Each carries one line a user can act on.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    #[error("simulator failed to start: {0}")]
    Start(String),
    #[error("simulator did not reply within {deadline_ms} ms (killed pid {pid})")]
    Timeout { deadline_ms: u64, pid: u32 },
    #[error("simulator exited unexpectedly ({status}); its stderr ended with:\n{stderr_tail}")]
    Crashed { status: String, stderr_tail: String },
    #[error("simulator protocol error: {0}")]
    Protocol(String),
    #[error("robot mismatch between engine and simulator: {0}")]
    Mismatch(String),
    #[error("invalid command: {0}")]
    InvalidCommand(String),
    #[error("invalid measured state: {0}")]
    InvalidState(String),
    /// a robot's watchdog stopped it (no fresh state in time, a non-finite state): it was sent zero
    /// velocities and takes no more commands
    #[error("watchdog: {0}")]
    Watchdog(String),
}

/// A robot that takes one command per tick and returns the measured state.
pub trait SimBackend {
    /// e.g. "kinematic" or "pybullet"
    fn name(&self) -> &'static str;
    /// Put the robot at whole-body state `x0` (at rest) and return the measured state.
    fn reset(&mut self, x0: &DVector<f64>) -> Result<MeasuredState, SimError>;
    /// Apply `cmd` for `dt` seconds of simulated time and return the state at the end.
    fn step(&mut self, cmd: &Command, dt: f64) -> Result<MeasuredState, SimError>;
    /// Push `link` with `force_n` (world frame, N) for `duration_s`. Backends without physics ignore it
    /// and return false.
    fn apply_force(
        &mut self,
        _link: &str,
        _force_n: [f64; 3],
        _duration_s: f64,
    ) -> Result<bool, SimError> {
        Ok(false)
    }
}
