pub mod ocp_qp;
pub use ocp_qp::{
    Block, OcpDims, OcpQp, OcpQpSolution, QpBackend, QpDataError, QpSparsity, QpStatus,
};
pub mod clarabel_backend;
pub use clarabel_backend::{ClarabelBackend, ClarabelSettings, QpSettingsError};
pub mod controller;
mod dense;
pub mod qp_dump;
pub mod rti;
pub use controller::{ControlMode, ControllerSettings, MpcController, TickReport};
pub use rti::{RtiSolver, RtiTimings};
pub mod riccati;
pub use riccati::{RiccatiBackend, RiccatiSettings};
