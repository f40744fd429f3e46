//! The interface between the control loop and a simulated (or, one day, real) robot.
use nalgebra::DVector;

/// What the gripper should do with this command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperCommand {
    /// keep whatever it is doing
    #[default]
    Hold,
    /// close the fingers; in pybullet this grasps the handle when within tolerance
    Close,
    /// open the fingers and release any grasp
    Open,
}

/// One command per control tick (100 Hz).
#[derive(Clone, Debug)]
pub struct Command {
    /// control u = (wheel_left, wheel_right, qdot_1..n) for diff-drive or (vx, vy, omega, qdot...) for omni,
    /// SI units (rad/s, m/s)
    pub u: DVector<f64>,
    /// the state the MPC predicts at the end of this tick (x_1 interpolated), used by joint PD controllers
    pub x_ref: DVector<f64>,
    pub gripper: GripperCommand,
}

/// Contact between a robot link and something else, as reported by the simulator.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Contact {
    pub robot_link: String,
    /// "world_object/link", e.g. "door/leaf" or "floor"
    pub other: String,
    pub normal_force_n: f64,
}

/// The measured state after a tick.
#[derive(Clone, Debug)]
pub struct MeasuredState {
    /// simulation time, s
    pub t: f64,
    /// whole-body state (x, y, theta, q_1..n)
    pub x: DVector<f64>,
    /// joint angles of world objects by name, e.g. "door/hinge" -> rad
    pub world_joints: Vec<(String, f64)>,
    /// true while the gripper holds something (pybullet grasp constraint active)
    pub grasped: bool,
    pub contacts: Vec<Contact>,
}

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
