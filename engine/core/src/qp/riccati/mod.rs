//! `RiccatiBackend`: a primal-dual interior point (Mehrotra predictor-corrector) for the OCP-structured
//! QP, whose Newton system is solved by a backward Riccati recursion and a forward pass over the knots,
//! so one iteration costs O(N (nx + nu)^3) with small dense blocks instead of a sparse LDL^T.
//!
//! Every bound side (x_lb, x_ub, u_lb, u_ub, g_lb, g_ub) that is finite becomes an inequality with a slack
//! t >= 0 and a multiplier lam >= 0. Eliminating slacks and multipliers from the Newton system leaves an
//! equality-constrained LQ problem with the barrier terms lam/t added to the stage Hessians; its
//! Riccati factorisation is computed once per iteration and reused by the predictor and the corrector.
//! Per knot the recursion forms P_{k+1} [B A] and [B A]^T P_{k+1} [B A] from the non-zeros of [B A]
//! (found once per solve: for the mobile manipulator A = I plus the heading column and B = the wheel
//! columns plus dt I, 25 of 190 entries), then takes a partial Cholesky of the (nu + nx) block
//! [Huu Hux; Hxu Hxx] of the Q-function (u first): its u columns give chol(Huu) and L_xu, and its
//! trailing block is left as the Schur complement Hxx - L_xu L_xu^T, which is P_k of the cost-to-go
//! (the classical Riccati recursion; P_N = Qbar_N). Pivots are floored (`reg_floor`), so a singular
//! block cannot stop the recursion; iterative refinement on the corrector (`refine_steps`) keeps the
//! residuals falling at tight tolerances. The hot loops are the slice kernels of `dense.rs`. All
//! buffers live in a workspace built once per `OcpDims`: no allocation per solve.
//! `RiccatiSettings::rti()` is the controller's tolerance, `Default` the full accuracy.
//!
//! Statuses: `Solved` at `tol` / `tol_comp`; `ReducedAccuracy` at the iteration limit or a stall
//! within `reduced_tol`; `PrimalInfeasible` from a Farkas certificate built from the growing
//! multipliers (and for crossed bounds); `NumericalError` for non-finite data or iterates. An
//! unbounded QP (singular cost, no bounds) is not detected as `DualInfeasible`: it ends as
//! `MaxIterations` or `NumericalError` (the RTI QPs have R > 0, so they are bounded).
//!
//! Budget (`max_iter`, `time_limit_s`): one solve, its warm-started attempt and its cold retry
//! together, takes at most `max_iter` iterations (`recovery_max_iter` right after a solve whose
//! iterate could not be applied). Out of budget, the last iterate is returned as
//! `BudgetLimited` (usable) when it satisfies the equalities and bounds and is within `budget_tol` of
//! optimal, else as `MaxIterations` / `MaxTime`; either way the solution buffer holds it and the next
//! warm start is centred at its complementarity, so the next solve resumes where this one stopped.
//!
//! Warm start (`warm_start`): the multipliers in the solution buffer (and the primal values too with
//! `warm_start_primal`), with slacks and multipliers pushed off the boundary. It is skipped when its
//! stationarity residual is not below `warm_start_residual_ratio` of the cold start's (a reference
//! jump), and abandoned for a cold start with the rest of the budget when it is not `Solved` within
//! `warm_start_max_iter` iterations or takes a step shorter than `warm_start_min_step`; the next
//! `warm_start_cooldown` solves then start cold (numbers: docs/tuning.md, docs/qp_budget.md).
mod dense;
mod infeasibility;
mod interior_point;
mod recursion;
mod settings;
mod workspace;

pub use settings::{RiccatiInfo, RiccatiSettings};

use crate::qp::{OcpQp, OcpQpSolution, QpBackend, QpDataError, QpSettingsError, QpStatus};
use nalgebra::DVector;
use std::time::Instant;
use workspace::{load_bounds, Workspace};

/// The Riccati interior point behind `QpBackend`.
pub struct RiccatiBackend {
    settings: RiccatiSettings,
    ws: Option<Workspace>,
    info: RiccatiInfo,
    last_error: Option<QpDataError>,
    /// solves left to start cold after an abandoned warm start
    cooldown: usize,
    /// the mean complementarity at which the last solve ran out of its budget (0 after a solve that
    /// finished): the next warm start is centred at it, so it resumes the interior point where the
    /// budget stopped it instead of near the boundary
    resume_mu: f64,
    /// whether the last solve's answer was usable
    last_usable: bool,
}

#[derive(Clone, Copy)]
enum Start {
    Cold,
    Warm,
}

impl RiccatiBackend {
    pub fn new(settings: RiccatiSettings) -> Result<Self, QpSettingsError> {
        settings.validate()?;
        Ok(RiccatiBackend {
            settings,
            ws: None,
            info: RiccatiInfo::default(),
            last_error: None,
            cooldown: 0,
            resume_mu: 0.0,
            last_usable: true,
        })
    }

    pub fn settings(&self) -> &RiccatiSettings {
        &self.settings
    }

    /// Change settings between solves (the workspace is kept).
    pub fn set_settings(&mut self, settings: RiccatiSettings) -> Result<(), QpSettingsError> {
        settings.validate()?;
        self.settings = settings;
        Ok(())
    }

    pub fn info(&self) -> &RiccatiInfo {
        &self.info
    }

    pub fn last_data_error(&self) -> Option<&QpDataError> {
        self.last_error.as_ref()
    }

    /// Solve, reporting malformed shapes as an error (misuse) instead of a status.
    pub fn try_solve(
        &mut self,
        qp: &OcpQp,
        sol: &mut OcpQpSolution,
    ) -> Result<QpStatus, QpDataError> {
        self.info = RiccatiInfo::default();
        sol.iterations = 0;
        if let Err(e) = qp.validate() {
            if e.is_non_finite() {
                self.last_error = Some(e);
                return Ok(QpStatus::NumericalError);
            }
            return Err(e);
        }
        self.last_error = None;
        let warm_ok = sol.matches(&qp.dims);
        sol.ensure_dims(&qp.dims);
        if qp.has_crossed_bounds() {
            return Ok(QpStatus::PrimalInfeasible);
        }
        if self.ws.as_ref().is_none_or(|w| w.dims != qp.dims) {
            self.ws = Some(Workspace::new(&qp.dims));
        }
        // once per solve: the warm attempt and its cold retry share the bounds
        load_bounds(self.ws.as_mut().expect("workspace built"), qp);
        // a buffer of zeros (a first solve) holds no warm start
        let mut warm =
            self.settings.warm_start && warm_ok && solution_is_finite(sol) && has_duals(sol);
        if warm && self.cooldown > 0 {
            self.cooldown -= 1;
            warm = false;
        }
        let t0 = Instant::now();
        // after a solve whose iterate could not be applied, one solve with the recovery budget
        let budget = if self.resume_mu > 0.0 && !self.last_usable {
            self.settings.recovery_max_iter
        } else {
            self.settings.max_iter
        };
        let mut status = if warm {
            let its = budget.min(self.settings.warm_start_max_iter);
            self.run(qp, sol, Start::Warm, its, t0)
        } else {
            self.run(qp, sol, Start::Cold, budget, t0)
        };
        self.info.warm_started = warm;
        if warm {
            self.info.warm_iterations = self.info.iterations;
        }
        // a warm start that does not reach full accuracy is abandoned for a cold start with the rest
        // of the budget; a usable warm answer is kept if the cold one is not
        let left = budget - self.info.iterations;
        if warm && status != QpStatus::Solved && status != QpStatus::MaxTime && left > 0 {
            let its = self.info.iterations;
            let warm_status = status;
            status = self.run(qp, sol, Start::Cold, left, t0);
            self.info.iterations += its;
            self.info.warm_started = false;
            self.info.cold_retry = true;
            self.cooldown = self.settings.warm_start_cooldown;
            if warm_status.is_usable() && !status.is_usable() {
                // the buffer still holds the warm answer
                self.info.warm_started = true;
                status = warm_status;
            }
        }
        if matches!(status, QpStatus::MaxIterations | QpStatus::MaxTime) {
            // out of budget: the last iterate is the next solve's warm start (not to be applied)
            interior_point::write_solution(self.ws.as_ref().expect("workspace built"), sol);
        }
        self.last_usable = status.is_usable();
        self.resume_mu = if status.is_budget_limited() && self.info.mu.is_finite() {
            self.info.mu
        } else {
            0.0
        };
        sol.iterations = self.info.iterations;
        Ok(status)
    }
}

fn has_duals(sol: &OcpQpSolution) -> bool {
    let nz = |v: &[DVector<f64>]| v.iter().any(|e| e.iter().any(|&x| x != 0.0));
    nz(&sol.pi) || nz(&sol.lam_x) || nz(&sol.lam_u) || nz(&sol.lam_g)
}

fn solution_is_finite(sol: &OcpQpSolution) -> bool {
    let fin = |v: &[DVector<f64>]| v.iter().all(|e| e.iter().all(|x| x.is_finite()));
    fin(&sol.x)
        && fin(&sol.u)
        && fin(&sol.pi)
        && fin(&sol.lam_x)
        && fin(&sol.lam_u)
        && fin(&sol.lam_g)
}

impl QpBackend for RiccatiBackend {
    fn name(&self) -> &'static str {
        "riccati"
    }

    /// Malformed shapes (a bug of the caller) are reported as `NumericalError`; use `try_solve` to get
    /// the error itself.
    fn solve(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution) -> QpStatus {
        match self.try_solve(qp, sol) {
            Ok(s) => s,
            Err(e) => {
                self.last_error = Some(e);
                QpStatus::NumericalError
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::dump::{max_primal_diff, synthetic_qp, SyntheticSpec};

    fn budget(max_iter: usize) -> RiccatiBackend {
        RiccatiBackend::new(RiccatiSettings {
            max_iter,
            ..RiccatiSettings::rti()
        })
        .unwrap()
    }

    #[test]
    fn a_solve_out_of_budget_gives_a_feasible_iterate_or_nothing_to_apply() {
        let spec = SyntheticSpec::reference(20);
        let (mut limited, mut held) = (0, 0);
        for seed in 0..4 {
            let qp = synthetic_qp(&spec, 500 + seed);
            let mut full = OcpQpSolution::zeros(&qp.dims);
            let mut b = budget(50);
            assert_eq!(b.solve(&qp, &mut full), QpStatus::Solved);
            let needed = b.info().iterations;
            assert!(needed > 4, "seed {seed}: {needed} iterations");
            for max_iter in 1..needed {
                let mut b = budget(max_iter);
                let mut sol = OcpQpSolution::zeros(&qp.dims);
                let st = b.solve(&qp, &mut sol);
                assert!(b.info().iterations <= max_iter, "{:?}", b.info());
                match st {
                    QpStatus::BudgetLimited => {
                        limited += 1;
                        // feasible to `reduced_tol`, relative to the size of x0 and c
                        let eq_scale = 1.0
                            + qp.c
                                .iter()
                                .chain([&qp.x0])
                                .map(|c| c.amax())
                                .fold(0.0, f64::max);
                        let v = qp.violation(&sol);
                        let tol = b.settings().reduced_tol * eq_scale;
                        assert!(v <= tol, "seed {seed}, budget {max_iter}: violation {v:e}");
                        let d = max_primal_diff(&sol, &full);
                        assert!(d < 0.1, "seed {seed}, budget {max_iter}: {d:e} off");
                    }
                    QpStatus::MaxIterations => {
                        held += 1;
                        assert!(!st.is_usable());
                        // the buffer holds the iterate, as the next solve's warm start
                        assert!(has_duals(&sol), "seed {seed}, budget {max_iter}");
                    }
                    QpStatus::ReducedAccuracy | QpStatus::Solved => {}
                    other => panic!("seed {seed}, budget {max_iter}: {other:?}"),
                }
            }
            // one iteration from a cold start is never good enough
            let mut sol = OcpQpSolution::zeros(&qp.dims);
            assert_eq!(budget(1).solve(&qp, &mut sol), QpStatus::MaxIterations);
        }
        assert!(limited > 0 && held > 0, "limited {limited}, held {held}");
    }
}
