//! wbmpc-sim: the robots wbmpc commands. `SimBackend` is the one interface; `kinematic` integrates the
//! engine's own model (no Python), `pybullet` drives the pybullet simulator in a child process.
pub mod backend;
pub mod kinematic;
pub mod pybullet;

pub use backend::{
    Command, Contact, GripperCommand, GripperState, MeasuredState, Measurement, SimBackend,
    SimError,
};
pub use kinematic::{Graspable, KinematicSim};
pub use pybullet::{PybulletConfig, PybulletSim};
