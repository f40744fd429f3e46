pub mod ocp_qp;
pub use ocp_qp::{OcpDims, OcpQp, OcpQpSolution, QpBackend, QpStatus};
