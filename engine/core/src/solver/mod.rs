//! The RTI-SQP solver (`RtiSolver`) and the controller around it (`MpcController`: fault handling,
//! one command per tick). Uses `ocp` for the problem and `qp` for the QP and its backends.
pub mod controller;
pub mod rti;
pub use controller::{ControlMode, ControllerSettings, MpcController, TickReport};
pub use rti::{RtiSolver, RtiTimings};
