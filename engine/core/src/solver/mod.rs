//! The RTI-SQP solver (`RtiSolver`), the controller around it (`MpcController`: fault handling, one
//! command per tick) and the hold-then-stop `FaultLadder` it shares with the IK-WBC baseline. Uses
//! `ocp` for the problem and `qp` for the QP and its backends.
pub mod controller;
pub mod fault;
pub mod rti;
pub use controller::{ControllerSettings, MpcController, TickReport};
pub use fault::{ControlMode, FaultLadder};
pub use rti::{RtiSolver, RtiTimings};
