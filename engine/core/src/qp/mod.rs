//! The OCP-structured QP that one RTI iteration solves (`OcpQp`, its solution, dimensions and
//! structural zeros), the outcome of a solve (`QpStatus`), the `QpBackend` trait and its backends
//! (the Riccati interior point, Clarabel), and QP dumps for offline replay. Depends on nothing else
//! in the crate: `ocp` builds QPs, `solver` solves them.
mod backend;
pub mod clarabel;
pub mod dump;
mod ocp_qp;
pub mod riccati;
mod status;

pub use backend::{QpBackend, QpSettingsError};
pub use clarabel::{ClarabelBackend, ClarabelSettings};
pub use ocp_qp::{Block, OcpDims, OcpQp, OcpQpSolution, QpDataError, QpSparsity};
pub use riccati::{RiccatiBackend, RiccatiInfo, RiccatiSettings};
pub use status::QpStatus;
