//! The robot: URDF loading and validation, the robot TOML file, kinematics, and the whole-body model.
mod dynamics;
mod error;
mod findings;
mod kinematics;
mod robot;
mod robot_file;
pub mod urdf;

pub use dynamics::Rk4Workspace;
pub use error::ModelError;
pub use kinematics::{world_from_base, KinematicsData};
pub use robot::{BaseKind, CollisionCircle, Finding, FrameId, Gripper, JointInfo, RobotModel};

#[cfg(test)]
mod tests;
