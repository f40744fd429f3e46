//! wbmpc-sim: the robots wbmpc commands. `SimBackend` is the one interface; `kinematic` integrates the
//! engine's own model (no Python), `pybullet` drives the pybullet simulator in a child process.
pub mod backend;

pub use backend::{Command, GripperCommand, MeasuredState, SimBackend, SimError};
