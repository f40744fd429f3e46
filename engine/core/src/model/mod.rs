//! The robot: URDF loading and validation, the robot TOML file, kinematics, and the whole-body model.
mod collision_proposal;
mod collision_shapes;
mod dynamics;
mod error;
mod findings;
mod kinematics;
mod link_groups;
mod mesh;
mod robot;
mod robot_file;
pub mod urdf;

pub use collision_proposal::{
    covering_shape, proposals_toml, propose_collision_shapes, ProposedShape,
};
pub use collision_shapes::{SampledLinkPair, CIRCLES_MIGRATION};
pub use dynamics::Rk4Workspace;
pub use mesh::{find_mesh, mesh_roots, mesh_vertices};

/// How far past a joint's limit a state may lie, rad: measured states the engine accepts from a
/// simulator (whose limits are soft), and the references it sends (the plan starts at the measured
/// state). One value for both sides: the pybullet server is started with it
/// (`--limit-tolerance-rad`), so it never refuses a reference the engine made from a state it accepted.
pub const JOINT_LIMIT_TOLERANCE_RAD: f64 = 0.05;
pub use error::ModelError;
pub use kinematics::{world_from_base, KinematicsData};
pub use robot::{BaseKind, Finding, FrameId, Gripper, JointInfo, RobotModel};

#[cfg(test)]
mod tests;
