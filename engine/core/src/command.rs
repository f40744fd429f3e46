//! `Command`: what the controller sends the robot once per tick, and what its gripper should do.
use nalgebra::DVector;

/// What the gripper should do with this command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperCommand {
    /// keep whatever it is doing
    #[default]
    Hold,
    /// close the fingers (in pybullet this grasps the handle when within tolerance)
    Close,
    /// open the fingers and release any grasp
    Open,
}

impl GripperCommand {
    /// "hold", "close" or "open"
    pub fn as_str(self) -> &'static str {
        match self {
            GripperCommand::Hold => "hold",
            GripperCommand::Close => "close",
            GripperCommand::Open => "open",
        }
    }
}

/// One command per control tick.
#[derive(Clone, Debug, PartialEq)]
pub struct Command {
    /// control u = (wheel_left, wheel_right, qdot_1..n) for diff-drive or (vx, vy, omega, qdot...) for
    /// omni, SI units (rad/s, m/s)
    pub u: DVector<f64>,
    /// the state the controller predicts at the end of this tick, used by joint PD controllers
    pub x_ref: DVector<f64>,
    pub gripper: GripperCommand,
}

impl Command {
    /// Zero controls, `x_ref` = `x`, gripper held: a robot told to stay where it is.
    pub fn hold_at(x: &DVector<f64>, nu: usize) -> Self {
        Command {
            u: DVector::zeros(nu),
            x_ref: x.clone(),
            gripper: GripperCommand::Hold,
        }
    }
}
