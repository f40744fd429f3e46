//! `QpStatus`: the outcome of one QP solve, shared by every backend.

/// Outcome of one QP solve. Misuse (wrong dimensions) is an `Err` of the backend; outcomes are this.
#[must_use]
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpStatus {
    Solved,
    ReducedAccuracy,
    /// the iteration or time budget ran out at an iterate that is feasible and near optimal (the
    /// backend's acceptance test, e.g. `RiccatiSettings::budget_tol`): usable, and the next solve's
    /// warm start continues from it
    BudgetLimited,
    /// the iteration budget ran out at an iterate that is not good enough: not usable (the controller
    /// holds its plan); the solution buffer holds the iterate as the next solve's warm start
    MaxIterations,
    /// as `MaxIterations`, for the time budget
    MaxTime,
    PrimalInfeasible,
    DualInfeasible,
    NumericalError,
}

impl QpStatus {
    /// Every status.
    pub const ALL: [QpStatus; 8] = [
        QpStatus::Solved,
        QpStatus::ReducedAccuracy,
        QpStatus::BudgetLimited,
        QpStatus::MaxIterations,
        QpStatus::MaxTime,
        QpStatus::PrimalInfeasible,
        QpStatus::DualInfeasible,
        QpStatus::NumericalError,
    ];

    /// The status of a spelling of `as_str`; also the older spelling without underscores
    /// ("primalinfeasible") of records made before it.
    pub fn parse(s: &str) -> Option<QpStatus> {
        let squash = |x: &str| x.replace('_', "");
        Self::ALL
            .into_iter()
            .find(|q| squash(q.as_str()) == squash(s))
    }

    /// Whether the step may be applied.
    pub fn is_usable(self) -> bool {
        matches!(
            self,
            QpStatus::Solved | QpStatus::ReducedAccuracy | QpStatus::BudgetLimited
        )
    }
    /// Whether the solve ran out of its iteration or time budget (usable or not).
    pub fn is_budget_limited(self) -> bool {
        matches!(
            self,
            QpStatus::BudgetLimited | QpStatus::MaxIterations | QpStatus::MaxTime
        )
    }
    /// The status in snake_case, as serde writes it (e.g. "primal_infeasible"): the one spelling for
    /// logs, records and metrics.
    pub fn as_str(self) -> &'static str {
        match self {
            QpStatus::Solved => "solved",
            QpStatus::ReducedAccuracy => "reduced_accuracy",
            QpStatus::BudgetLimited => "budget_limited",
            QpStatus::MaxIterations => "max_iterations",
            QpStatus::MaxTime => "max_time",
            QpStatus::PrimalInfeasible => "primal_infeasible",
            QpStatus::DualInfeasible => "dual_infeasible",
            QpStatus::NumericalError => "numerical_error",
        }
    }
    /// Coarse class used to compare backends: solved / not solved / infeasible / numerical.
    pub fn class(self) -> &'static str {
        match self {
            QpStatus::Solved | QpStatus::ReducedAccuracy => "solved",
            QpStatus::BudgetLimited | QpStatus::MaxIterations | QpStatus::MaxTime => "limit",
            QpStatus::PrimalInfeasible | QpStatus::DualInfeasible => "infeasible",
            QpStatus::NumericalError => "numerical",
        }
    }
}

impl std::fmt::Display for QpStatus {
    /// `as_str`
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::QpStatus;

    #[test]
    fn as_str_is_the_serde_spelling() {
        for s in QpStatus::ALL {
            let json = serde_json::to_value(s).unwrap();
            assert_eq!(json.as_str(), Some(s.as_str()));
            assert_eq!(s.to_string(), s.as_str());
            assert_eq!(QpStatus::parse(s.as_str()), Some(s));
        }
        assert_eq!(
            QpStatus::parse("primalinfeasible"),
            Some(QpStatus::PrimalInfeasible)
        );
        assert_eq!(QpStatus::parse("unknown"), None);
    }
}
