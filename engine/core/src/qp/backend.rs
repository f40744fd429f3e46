//! `QpBackend`: the interface every QP solver implements, and the error of a setting out of range.
use super::{OcpQp, OcpQpSolution, QpStatus};

/// A QP solver for `OcpQp`. Implementations keep their workspace between calls (built on the first
/// call for a given `OcpDims`, then updated in place).
pub trait QpBackend: Send {
    /// A short name for logs and benchmarks, e.g. "clarabel".
    fn name(&self) -> &'static str;
    /// Solve `qp`, writing the solution into `sol` (which also holds the warm start, if the backend uses one).
    fn solve(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution) -> QpStatus;
}

/// A setting out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid qp solver setting '{name}' = {value}: {why}")]
pub struct QpSettingsError {
    pub name: &'static str,
    pub value: f64,
    pub why: &'static str,
}
