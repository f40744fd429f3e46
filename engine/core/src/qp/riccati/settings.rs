//! `RiccatiSettings`: the interior point's tolerances, limits and warm-start policy, with a default
//! per field and `validate`; and `RiccatiInfo`, what the last solve did.
use crate::qp::QpSettingsError;

/// The iteration budget of `RiccatiSettings::rti()`: 50, not binding in the runs measured here. A
/// tight budget (8 bounds the reference scenario's p99 tick at about 2x its median,
/// docs/qp_budget.md) is opt-in (`SessionSettings::qp_max_iterations`, `--qp-max-iterations 8`):
/// as a default it held the plan for 4-9 ticks at the start of a reach from the paper's start
/// points and about 105 ticks per door run.
pub const RTI_MAX_ITER: usize = 50;

/// Settings of the Riccati interior point, with the default of each field.
#[derive(Clone, Debug, PartialEq)]
pub struct RiccatiSettings {
    /// the iteration budget of one solve, a warm-started attempt and its cold retry together
    /// (default 50; `rti()` 8)
    pub max_iter: usize,
    /// the iteration budget of a solve that follows one that ran out of budget at an iterate not good
    /// enough to apply (default 50): the controller holds its plan for that one tick and the next
    /// solve may finish, instead of the held plan drifting into a safe stop (docs/qp_budget.md)
    pub recovery_max_iter: usize,
    /// the wall-clock budget of one solve in seconds, both attempts together, `f64::INFINITY` for
    /// none (default infinity)
    pub time_limit_s: f64,
    /// a solve that runs out of its budget returns its last iterate as `BudgetLimited` (usable) when
    /// that iterate satisfies the equalities and bounds to `reduced_tol` and its stationarity residual
    /// (relative, as `tol`) and mean complementarity are within this; otherwise `MaxIterations` /
    /// `MaxTime` (default 1e-3; why: docs/qp_budget.md)
    pub budget_tol: f64,
    /// stop when the stationarity, equality and inequality residuals (inf-norm, relative to
    /// 1 + size of the cost data / of x0 and c) are below this (default 1e-9) ...
    pub tol: f64,
    /// ... and the mean complementarity lam^T t / m is below this (default 1e-11; the primal error at
    /// a weakly active bound goes like sqrt(mu), so this decides the accuracy of the solution)
    pub tol_comp: f64,
    /// accept the iterate as `ReducedAccuracy` at the iteration limit or a stall if the residuals and
    /// every complementarity pair lam * t are within this (default 1e-5)
    pub reduced_tol: f64,
    /// floor on the Cholesky pivots of the control blocks (default 1e-10)
    pub reg_floor: f64,
    /// fraction of the step to the boundary (default 0.995)
    pub fraction_to_boundary: f64,
    /// Gondzio centrality correctors per iteration, tried while the step is shorter than 0.9 (default
    /// 1; 0 for plain Mehrotra). Each costs one more solve with the iteration's factorisation; on the
    /// QPs after a reference jump they keep an out-of-budget iterate near the solution: with a budget
    /// of 8 the reference loop's phase B stays on the path of the unbudgeted solver (docs/qp_budget.md)
    pub centrality_correctors: usize,
    /// start from the primal and dual values found in the solution buffer (default true). If that
    /// solve fails the backend retries once from a cold start.
    pub warm_start: bool,
    /// iterative-refinement steps on the corrector's Newton system once mu < 1e-4 (default 1): the
    /// barrier terms of nearly active bounds make the blocks ill-conditioned, refinement keeps the
    /// residuals falling
    pub refine_steps: usize,
    /// take the primal values of the warm start from the solution buffer too (default false: only the
    /// multipliers; in RTI the buffer holds the previous step, and the new step is near zero)
    pub warm_start_primal: bool,
    /// iterations allowed to a warm-started solve before it is abandoned for a cold start (default 8)
    pub warm_start_max_iter: usize,
    /// after an abandoned warm start, this many solves start cold before warm starts are tried again
    /// (default 4)
    pub warm_start_cooldown: usize,
    /// a warm-started solve is abandoned (and repeated cold) as soon as one of its steps is shorter
    /// than this fraction of the Newton step (default 0.3)
    pub warm_start_min_step: f64,
    /// a warm start is tried only when its stationarity residual is below this fraction of the cold
    /// start's; otherwise the solve starts cold at once (default 0.5; infinity: always try). After a
    /// reference jump the previous multipliers explain none of the new gradient, and such a warm
    /// start only crawls (docs/qp_budget.md)
    pub warm_start_residual_ratio: f64,
    /// smallest slack of a warm start, which keeps it away from the boundary (default 1e-2)
    pub warm_start_floor: f64,
    /// smallest complementarity lam * t of a warm start: multipliers are raised to at least this over
    /// the slack, which puts the start near the central path (default 1e-4)
    pub warm_start_mu: f64,
}

impl Default for RiccatiSettings {
    fn default() -> Self {
        RiccatiSettings {
            max_iter: 50,
            recovery_max_iter: 50,
            time_limit_s: f64::INFINITY,
            budget_tol: 1e-3,
            tol: 1e-9,
            tol_comp: 1e-11,
            reduced_tol: 1e-5,
            reg_floor: 1e-10,
            fraction_to_boundary: 0.995,
            centrality_correctors: 1,
            warm_start: true,
            warm_start_primal: false,
            warm_start_max_iter: 8,
            warm_start_cooldown: 4,
            warm_start_min_step: 0.3,
            warm_start_residual_ratio: 0.5,
            refine_steps: 1,
            warm_start_floor: 1e-2,
            warm_start_mu: 1e-4,
        }
    }
}

impl RiccatiSettings {
    /// The settings of the RTI controller: residuals 1e-8, mean complementarity 1e-9, no iterative
    /// refinement, a budget of 8 iterations per solve, warm starts abandoned after 5 iterations and
    /// then not tried for 1 solve (why: docs/tuning.md, docs/qp_budget.md). `Default` is the full
    /// accuracy, used for the cross-check against Clarabel.
    pub fn rti() -> Self {
        RiccatiSettings {
            max_iter: RTI_MAX_ITER,
            tol: 1e-8,
            tol_comp: 1e-9,
            refine_steps: 0,
            warm_start_max_iter: 5,
            warm_start_cooldown: 1,
            ..Default::default()
        }
    }

    pub fn validate(&self) -> Result<(), QpSettingsError> {
        let bad = |name, value, why| Err(QpSettingsError { name, value, why });
        if self.max_iter == 0 {
            return bad("max_iter", 0.0, "must be at least 1");
        }
        if self.recovery_max_iter == 0 {
            return bad("recovery_max_iter", 0.0, "must be at least 1");
        }
        if self.time_limit_s.is_nan() || self.time_limit_s <= 0.0 {
            return bad(
                "time_limit_s",
                self.time_limit_s,
                "must be positive (infinity for none)",
            );
        }
        for (name, v) in [
            ("tol", self.tol),
            ("tol_comp", self.tol_comp),
            ("reduced_tol", self.reduced_tol),
            ("reg_floor", self.reg_floor),
            ("budget_tol", self.budget_tol),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return bad(name, v, "must be in (0, 1)");
            }
        }
        if self.reduced_tol < self.tol {
            return bad(
                "reduced_tol",
                self.reduced_tol,
                "must not be smaller than tol",
            );
        }
        if self.budget_tol < self.reduced_tol {
            return bad(
                "budget_tol",
                self.budget_tol,
                "must not be smaller than reduced_tol",
            );
        }
        if !(self.fraction_to_boundary > 0.5 && self.fraction_to_boundary < 1.0) {
            return bad(
                "fraction_to_boundary",
                self.fraction_to_boundary,
                "must be in (0.5, 1)",
            );
        }
        if !(self.warm_start_min_step >= 0.0 && self.warm_start_min_step < 1.0) {
            return bad(
                "warm_start_min_step",
                self.warm_start_min_step,
                "must be in [0, 1)",
            );
        }
        if self.warm_start_residual_ratio.is_nan() || self.warm_start_residual_ratio <= 0.0 {
            return bad(
                "warm_start_residual_ratio",
                self.warm_start_residual_ratio,
                "must be positive (infinity: always try the warm start)",
            );
        }
        if !(self.warm_start_floor.is_finite() && self.warm_start_floor > 0.0) {
            return bad(
                "warm_start_floor",
                self.warm_start_floor,
                "must be positive",
            );
        }
        if !(self.warm_start_mu.is_finite() && self.warm_start_mu > 0.0) {
            return bad("warm_start_mu", self.warm_start_mu, "must be positive");
        }
        Ok(())
    }
}

/// What happened in the last solve (for benchmarks and logs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RiccatiInfo {
    pub iterations: usize,
    /// whether the warm start was used (and not abandoned for a cold start)
    pub warm_started: bool,
    /// whether a failed warm-started solve was repeated from a cold start
    pub cold_retry: bool,
    /// iterations of the warm-started attempt (included in `iterations`; 0 for a cold solve)
    pub warm_iterations: usize,
    /// final residuals: stationarity, equalities, inequalities, mean complementarity
    pub res_stat: f64,
    pub res_eq: f64,
    pub res_ineq: f64,
    pub mu: f64,
    /// number of Cholesky pivots raised to the floor in the last factorisation
    pub floored_pivots: usize,
}
