//! `QpStatus`: the outcome of one QP solve, shared by every backend.

/// Outcome of one QP solve. Misuse (wrong dimensions) is an `Err` of the backend; outcomes are this.
#[must_use]
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpStatus {
    Solved,
    ReducedAccuracy,
    MaxIterations,
    MaxTime,
    PrimalInfeasible,
    DualInfeasible,
    NumericalError,
}

impl QpStatus {
    /// Whether the step may be applied.
    pub fn is_usable(self) -> bool {
        matches!(self, QpStatus::Solved | QpStatus::ReducedAccuracy)
    }
    /// Coarse class used to compare backends: solved / not solved / infeasible / numerical.
    pub fn class(self) -> &'static str {
        match self {
            QpStatus::Solved | QpStatus::ReducedAccuracy => "solved",
            QpStatus::MaxIterations | QpStatus::MaxTime => "limit",
            QpStatus::PrimalInfeasible | QpStatus::DualInfeasible => "infeasible",
            QpStatus::NumericalError => "numerical",
        }
    }
}
