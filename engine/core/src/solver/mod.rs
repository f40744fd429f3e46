pub mod ocp_qp;
pub use ocp_qp::{OcpDims, OcpQp, OcpQpSolution, QpBackend, QpDataError, QpStatus};
pub mod clarabel_backend;
pub use clarabel_backend::{ClarabelBackend, ClarabelSettings, QpSettingsError};
pub mod qp_dump;
