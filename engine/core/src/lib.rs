//! wbmpc-core: the numerics of wbmpc. Robot model and kinematics (`model`), the optimal control problem
//! (`ocp`), the QP it linearises into and the QP solvers (`qp`), and the RTI-SQP solver (`solver`).
//! Nothing here knows about scripts or Python.
pub mod collision;
pub mod command;
pub mod ik_wbc;
pub mod measurement;
pub mod model;
pub mod ocp;
pub mod qp;
pub mod reference_scenario;
pub mod solver;
pub mod world;

pub use command::{Command, GripperCommand};
pub use measurement::{Contact, GripperState, Measurement};
