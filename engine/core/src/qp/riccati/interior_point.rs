//! The interior point: Mehrotra predictor-corrector iterations (`RiccatiBackend::run`), the cold and
//! warm starts, the residuals, the Newton step through the Riccati recursion, and the step length.
use super::dense::{self, axpy, mtv_add, mv_add};
use super::infeasibility::primal_infeasible;
use super::recursion::{factorise, solve_lq};
use super::workspace::{
    amax, copy, eval_v, map_to_xu, stack_value_vector, Knot, SoftSide, Workspace,
};
use super::RiccatiSettings;
use super::{RiccatiBackend, Start};
use crate::qp::{OcpQp, OcpQpSolution, QpStatus};
use nalgebra::DVector;
use std::time::Instant;

impl RiccatiBackend {
    /// One interior-point attempt from `start` of at most `max_iter` iterations, within the solve's
    /// time budget counted from `t0`, on the bounds `load_bounds` put into the workspace; the solution
    /// buffer is written only when usable.
    pub(super) fn run(
        &mut self,
        qp: &OcpQp,
        sol: &mut OcpQpSolution,
        start: Start,
        max_iter: usize,
        t0: Instant,
    ) -> QpStatus {
        let s = self.settings.clone();
        let ws = self.ws.as_mut().expect("workspace built");
        match start {
            Start::Cold => cold_start(ws, qp),
            Start::Warm => warm_start(
                ws,
                qp,
                sol,
                s.warm_start_floor,
                s.warm_start_mu.max(self.resume_mu),
                s.warm_start_primal,
            ),
        }
        // scales for the relative tolerances
        let grad_scale = 1.0
            + qp.q_vec
                .iter()
                .chain(&qp.r_vec)
                .map(amax)
                .fold(0.0, f64::max)
            + qp.q_mat
                .iter()
                .chain(&qp.r_mat)
                .map(|m| m.amax())
                .fold(0.0, f64::max);
        let eq_scale = 1.0 + qp.c.iter().map(amax).fold(amax(&qp.x0), f64::max);
        let mut status = QpStatus::MaxIterations;
        let mut stalls = 0;
        let mut mu_raises = 0;
        for it in 0..max_iter {
            self.info.iterations = it + 1;
            let (res_stat, res_eq, res_ineq, mu) = residuals(ws, qp);
            self.info.res_stat = res_stat;
            self.info.res_eq = res_eq;
            self.info.res_ineq = res_ineq;
            self.info.mu = mu;
            if !(res_stat.is_finite()
                && res_eq.is_finite()
                && res_ineq.is_finite()
                && mu.is_finite())
            {
                status = QpStatus::NumericalError;
                break;
            }
            // a warm start must beat the cold start's stationarity residual to be worth trying; with
            // the same primal start (the rollout) the two differ only in their multipliers
            if it == 0
                && matches!(start, Start::Warm)
                && !s.warm_start_primal
                && s.warm_start_residual_ratio.is_finite()
                && res_stat > s.warm_start_residual_ratio * cold_stationarity(ws, qp)
            {
                // the previous multipliers explain too little of the new gradient (a reference
                // jump): not worth an iteration
                self.info.iterations = 0;
                break;
            }
            let done = res_stat <= s.tol * grad_scale
                && res_eq <= s.tol * eq_scale
                && res_ineq <= s.tol * eq_scale
                && mu <= s.tol_comp;
            if done {
                self.info.iterations = it;
                status = QpStatus::Solved;
                break;
            }
            if it >= 3 && primal_infeasible(ws, qp) {
                status = QpStatus::PrimalInfeasible;
                break;
            }
            if t0.elapsed().as_secs_f64() > s.time_limit_s {
                status = QpStatus::MaxTime;
                break;
            }
            // predictor: rc = lam t
            self.info.floored_pivots = factorise(ws, qp, s.reg_floor);
            complementarity_rhs(ws, 0.0, false);
            solve_newton(ws, qp, 0);
            // a step that is not finite (barrier terms of ~1e20 at strongly active bounds can break the
            // recursion) is never taken: the last iterate is classified below
            if !step_is_finite(ws) {
                status = QpStatus::NumericalError;
                break;
            }
            let alpha_aff = step_length(ws, 1.0);
            let mu_aff = complementarity_after(ws, alpha_aff);
            let sigma = if mu > 0.0 {
                (mu_aff / mu).clamp(0.0, 1.0).powi(3)
            } else {
                0.0
            };
            // corrector: rc = lam t + dt_aff dlam_aff - sigma mu
            for kn in ws.knots.iter_mut() {
                kn.aff_dt_l.copy_from(&kn.dt_l);
                kn.aff_dt_u.copy_from(&kn.dt_u);
                kn.aff_dlam_l.copy_from(&kn.dlam_l);
                kn.aff_dlam_u.copy_from(&kn.dlam_u);
                if kn.any_soft {
                    let rows = kn.soft_rows();
                    for side in [&mut kn.soft_l, &mut kn.soft_u] {
                        for i in rows.clone() {
                            side.aff_ds[i] = side.ds[i];
                            side.aff_dlam[i] = side.dlam[i];
                        }
                    }
                }
            }
            complementarity_rhs(ws, sigma * mu, true);
            // refinement matters only once the barrier terms are large (mu small)
            let refine = if mu < 1e-4 { s.refine_steps } else { 0 };
            solve_newton(ws, qp, refine);
            let mut alpha =
                (s.fraction_to_boundary * step_length(ws, 1.0 / s.fraction_to_boundary)).min(1.0);
            // Mehrotra's second-order term can make a feasible iterate cycle: on a degenerate QP
            // (two nearly active rows at neighbouring knots, seen on a closed-loop QP) the mean
            // complementarity went up and down with period 4 for hundreds of iterations. From the
            // second step of a solve that would raise it at a feasible iterate, such a step is
            // replaced by the centring step without that term (the first is left alone: one raise
            // is common and harmless, and changing it changes the closed loop's paths).
            if alpha.is_finite()
                && res_eq <= s.tol * eq_scale
                && res_ineq <= s.tol * eq_scale
                && complementarity_after(ws, alpha) > mu
            {
                mu_raises += 1;
            }
            if mu_raises >= 2 && alpha.is_finite() && complementarity_after(ws, alpha) > mu {
                complementarity_rhs(ws, sigma * mu, false);
                solve_newton(ws, qp, refine);
                alpha = (s.fraction_to_boundary * step_length(ws, 1.0 / s.fraction_to_boundary))
                    .min(1.0);
            }
            if s.centrality_correctors > 0 && alpha.is_finite() && alpha < GONDZIO_MAX_ALPHA {
                alpha = centrality_correctors(ws, qp, alpha, sigma * mu, &s, refine);
            }
            if !alpha.is_finite() || !step_is_finite(ws) {
                status = QpStatus::NumericalError;
                break;
            }
            take_step(ws, alpha);
            if matches!(start, Start::Warm) && alpha < s.warm_start_min_step {
                break;
            }
            if alpha < 1e-8 {
                stalls += 1;
                if stalls >= 3 {
                    status = QpStatus::NumericalError;
                    break;
                }
            } else {
                stalls = 0;
            }
        }
        if matches!(
            status,
            QpStatus::MaxIterations | QpStatus::MaxTime | QpStatus::NumericalError
        ) {
            let (res_stat, res_eq, res_ineq, mu) = residuals(ws, qp);
            let ok = |tol: f64, tol_comp: f64| {
                res_stat <= tol * grad_scale
                    && res_eq <= tol * eq_scale
                    && res_ineq <= tol * eq_scale
                    && mu <= tol_comp
            };
            // the mean complementarity can hide one pair far from complementary (seen on a real QP:
            // mean 1.6e-6, one pair 3e-4, primal off by 5e-2), so the fallbacks check every pair
            let worst_pair = max_complementarity(ws);
            if ok(s.tol, s.tol_comp) && worst_pair <= s.reduced_tol * 1e-2 {
                status = QpStatus::Solved;
            } else if ok(s.reduced_tol, s.reduced_tol) && worst_pair <= s.reduced_tol {
                status = QpStatus::ReducedAccuracy;
            } else if status != QpStatus::NumericalError
                && res_eq <= s.reduced_tol * eq_scale
                && res_ineq <= s.reduced_tol * eq_scale
                && res_stat <= s.budget_tol * grad_scale
                && mu <= s.budget_tol
            {
                // out of budget at a feasible, nearly optimal iterate (a point near the central path)
                status = QpStatus::BudgetLimited;
            } else if primal_infeasible(ws, qp) {
                status = QpStatus::PrimalInfeasible;
            }
        }
        if status.is_usable() {
            write_solution(ws, sol);
        }
        status
    }
}

/// tmp_x, tmp_u = the cost gradient of knot `k` plus the bound multipliers in tmp_v (upper minus lower,
/// per entry of v) mapped to x and u: the stationarity residual before the dynamics' multipliers.
fn gradient_plus_bound_terms(kn: &mut Knot, qp: &OcpQp, k: usize) {
    copy(&mut kn.tmp_x, &kn.grad_x);
    copy(&mut kn.tmp_u, &kn.grad_u);
    map_to_xu(
        kn.tmp_v.as_slice(),
        &qp.c_mat[k],
        &qp.d_mat[k],
        kn.tmp_x.as_mut_slice(),
        kn.tmp_u.as_mut_slice(),
    );
}

/// The stationarity residual of the cold start's multipliers (pi = 0, lam = 1 on every bound side) at
/// the primal iterate whose cost gradient `residuals` left in the workspace.
pub(super) fn cold_stationarity(ws: &mut Workspace, qp: &OcpQp) -> f64 {
    let n = ws.dims.n;
    let mut r = 0.0f64;
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        let nv = kn.v.len();
        for i in 0..nv {
            kn.tmp_v[i] = kn.has_u[i] - kn.has_l[i];
        }
        gradient_plus_bound_terms(kn, qp, k);
        if k < n {
            r = r.max(amax(&kn.tmp_u));
        }
        if k >= 1 {
            r = r.max(amax(&kn.tmp_x));
        }
    }
    r
}

/// The mean complementarity lam^T t / m after a step of length `alpha` along the step in the
/// workspace (0 with no inequalities).
pub(super) fn complementarity_after(ws: &Workspace, alpha: f64) -> f64 {
    if ws.m == 0 {
        return 0.0;
    }
    let mut sum = 0.0;
    for kn in ws.knots.iter() {
        let nv = kn.v.len();
        let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
        let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
        let (tl, tu) = (&kn.t_l.as_slice()[..nv], &kn.t_u.as_slice()[..nv]);
        let (dll, dlu) = (&kn.dlam_l.as_slice()[..nv], &kn.dlam_u.as_slice()[..nv]);
        let (dtl, dtu) = (&kn.dt_l.as_slice()[..nv], &kn.dt_u.as_slice()[..nv]);
        for i in 0..nv {
            sum += hl[i] * (tl[i] + alpha * dtl[i]) * (ll[i] + alpha * dll[i]);
            sum += hu[i] * (tu[i] + alpha * dtu[i]) * (lu[i] + alpha * dlu[i]);
        }
        if kn.any_soft {
            for side in [&kn.soft_l, &kn.soft_u] {
                for i in kn.soft_rows() {
                    sum += (side.s[i] + alpha * side.ds[i]) * (side.lam[i] + alpha * side.dlam[i]);
                }
            }
        }
    }
    sum / ws.m as f64
}

/// The complementarity right-hand side rc = lam t - sigma_mu of every pair (lam_s s for the slacks
/// of soft sides), plus Mehrotra's second-order term dt_aff dlam_aff (of the predictor step saved in
/// `aff_*`) if `second_order`. The predictor's is `(0, false)`.
pub(super) fn complementarity_rhs(ws: &mut Workspace, sigma_mu: f64, second_order: bool) {
    for kn in ws.knots.iter_mut() {
        let nv = kn.v.len();
        let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
        let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
        let (tl, tu) = (&kn.t_l.as_slice()[..nv], &kn.t_u.as_slice()[..nv]);
        let (rl, ru) = (
            &mut kn.rc_l.as_mut_slice()[..nv],
            &mut kn.rc_u.as_mut_slice()[..nv],
        );
        // one expression per entry, in this order: the closed loops are sensitive to the rounding
        // (the door run's wheel-at-limit ticks went 177 -> 259 when the term was added afterwards)
        if second_order {
            let (dll, dlu) = (
                &kn.aff_dlam_l.as_slice()[..nv],
                &kn.aff_dlam_u.as_slice()[..nv],
            );
            let (dtl, dtu) = (&kn.aff_dt_l.as_slice()[..nv], &kn.aff_dt_u.as_slice()[..nv]);
            for i in 0..nv {
                rl[i] = hl[i] * (ll[i] * tl[i] + dtl[i] * dll[i] - sigma_mu);
                ru[i] = hu[i] * (lu[i] * tu[i] + dtu[i] * dlu[i] - sigma_mu);
            }
        } else {
            for i in 0..nv {
                rl[i] = hl[i] * (ll[i] * tl[i] - sigma_mu);
                ru[i] = hu[i] * (lu[i] * tu[i] - sigma_mu);
            }
        }
        if kn.any_soft {
            let rows = kn.soft_rows();
            for side in [&mut kn.soft_l, &mut kn.soft_u] {
                for i in rows.clone() {
                    side.rc[i] = if side.rho[i] > 0.0 {
                        let so = if second_order {
                            side.aff_ds[i] * side.aff_dlam[i]
                        } else {
                            0.0
                        };
                        side.lam[i] * side.s[i] + so - sigma_mu
                    } else {
                        0.0
                    };
                }
            }
        }
    }
}

/// Centrality correctors are tried only while the step is shorter than this.
const GONDZIO_MAX_ALPHA: f64 = 0.9;

/// Gondzio's multiple centrality correctors (Gondzio 1996; Colombo and Gondzio 2008): while the step
/// length `alpha` is short, aim the step at a trial length 0.1 further on, moving the complementarity
/// products that the trial point would leave outside [0.1, 10] times the target `sigma_mu` back to
/// that interval (a large product is lowered by at most 10 `sigma_mu`). A corrector is kept when it
/// lengthens the step by at least 1 %, otherwise the previous step is restored and the search ends.
/// Each corrector costs one more solve with this iteration's factorisation; the step is kept within
/// the iteration, so the returned length is the one to take. Not tried with soft sides (their slack
/// pairs are not corrected; the softened re-solve is rare). Returns the step length.
pub(super) fn centrality_correctors(
    ws: &mut Workspace,
    qp: &OcpQp,
    mut alpha: f64,
    sigma_mu: f64,
    s: &RiccatiSettings,
    refine: usize,
) -> f64 {
    const DELTA: f64 = 0.1;
    const BETA_MIN: f64 = 0.1;
    const BETA_MAX: f64 = 10.0;
    // (a NaN target would make `clamp` panic: not finite, no corrector)
    if !(sigma_mu > 0.0 && sigma_mu.is_finite()) || ws.knots.iter().any(|k| k.any_soft) {
        return alpha;
    }
    let ftb = s.fraction_to_boundary;
    let (lo, hi) = (BETA_MIN * sigma_mu, BETA_MAX * sigma_mu);
    for _ in 0..s.centrality_correctors {
        if alpha >= GONDZIO_MAX_ALPHA {
            break;
        }
        let a_trial = (alpha / ftb + DELTA).min(1.0);
        for kn in ws.knots.iter_mut() {
            kn.save_step();
            let nv = kn.v.len();
            for i in 0..nv {
                if kn.has_l[i] > 0.0 {
                    let v =
                        (kn.t_l[i] + a_trial * kn.dt_l[i]) * (kn.lam_l[i] + a_trial * kn.dlam_l[i]);
                    kn.rc_l[i] -= (v.clamp(lo, hi) - v).max(-hi);
                }
                if kn.has_u[i] > 0.0 {
                    let v =
                        (kn.t_u[i] + a_trial * kn.dt_u[i]) * (kn.lam_u[i] + a_trial * kn.dlam_u[i]);
                    kn.rc_u[i] -= (v.clamp(lo, hi) - v).max(-hi);
                }
            }
        }
        solve_newton(ws, qp, refine);
        let a_new = (ftb * step_length(ws, 1.0 / ftb)).min(1.0);
        if a_new.is_finite() && step_is_finite(ws) && a_new >= 1.01 * alpha {
            alpha = a_new;
        } else {
            for kn in ws.knots.iter_mut() {
                kn.restore_step();
            }
            break;
        }
    }
    alpha
}

/// Whether the Newton step in the workspace is finite everywhere.
pub(super) fn step_is_finite(ws: &Workspace) -> bool {
    // a sum is finite only if every term is (an overflow to infinity is refused too)
    let mut sum = 0.0;
    for kn in &ws.knots {
        for v in [
            &kn.dx, &kn.du, &kn.pi_new, &kn.dt_l, &kn.dt_u, &kn.dlam_l, &kn.dlam_u,
        ] {
            sum += v.as_slice().iter().sum::<f64>();
        }
    }
    sum.is_finite()
}

/// Largest lam * t over the sides that exist.
pub(super) fn max_complementarity(ws: &Workspace) -> f64 {
    let mut m = 0.0f64;
    for kn in &ws.knots {
        for i in 0..kn.v.len() {
            m = m
                .max(kn.has_l[i] * kn.lam_l[i] * kn.t_l[i])
                .max(kn.has_u[i] * kn.lam_u[i] * kn.t_u[i])
                .max(kn.soft_l.lam[i] * kn.soft_l.s[i])
                .max(kn.soft_u.lam[i] * kn.soft_u.s[i]);
        }
    }
    m
}

/// Set slacks from the current v: t = max(distance to the bound, floor); sides that do not exist get 1.
pub(super) fn slacks_from_v(kn: &mut Knot, floor: f64) {
    for i in 0..kn.v.len() {
        kn.t_l[i] = if kn.has_l[i] > 0.0 {
            (kn.v[i] - kn.lb[i]).max(floor)
        } else {
            1.0
        };
        kn.t_u[i] = if kn.has_u[i] > 0.0 {
            (kn.ub[i] - kn.v[i]).max(floor)
        } else {
            1.0
        };
    }
}

/// Cold start: u = 0 moved inside its bounds, x rolled out through the dynamics, slacks at least 1,
/// multipliers 1 (`soft_start` for soft sides).
pub(super) fn cold_start(ws: &mut Workspace, qp: &OcpQp) {
    rollout(ws, qp);
    for kn in ws.knots.iter_mut() {
        slacks_from_v(kn, 1.0);
        kn.lam_l.copy_from(&kn.has_l);
        kn.lam_u.copy_from(&kn.has_u);
        kn.pi.fill(0.0);
        if kn.any_soft {
            for (side, lam) in [
                (&mut kn.soft_l, &mut kn.lam_l),
                (&mut kn.soft_u, &mut kn.lam_u),
            ] {
                soft_start(side, lam, 0.5, 1.0);
            }
        }
    }
}

/// The multipliers and slacks of the soft sides from the side multipliers `lam` (lowered to at most
/// `share` of rho): the slack's multiplier takes the rest of rho (so the slacks' stationarity holds),
/// and the slack is `mu` over it (a slack that is not needed starts near zero). Starting the slack at 1
/// with multiplier 1 instead leaves a residual of rho that swamps the first steps (seen with rho = 1e4:
/// steps of 1e-7, then divergence).
fn soft_start(side: &mut SoftSide, lam: &mut DVector<f64>, share: f64, mu: f64) {
    for i in 0..lam.len() {
        let rho = side.rho[i];
        if rho > 0.0 {
            lam[i] = lam[i].min(share * rho);
            side.lam[i] = rho - lam[i];
            side.s[i] = mu / side.lam[i];
        }
    }
}

/// Primal start: u = 0 moved inside its bounds, x rolled out through the dynamics from x0; fills v.
pub(super) fn rollout(ws: &mut Workspace, qp: &OcpQp) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    ws.knots[0].x.copy_from(&qp.x0);
    for k in 0..=n {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        for i in 0..kn.nu {
            let (l, u) = (kn.lb[nx + i], kn.ub[nx + i]);
            kn.u[i] = if l.is_finite() && u.is_finite() {
                if l < 0.0 && u > 0.0 {
                    0.0
                } else {
                    0.5 * (l + u)
                }
            } else if l.is_finite() {
                l.max(0.0) + if l >= 0.0 { 1.0 } else { 0.0 }
            } else if u.is_finite() {
                u.min(0.0) - if u <= 0.0 { 1.0 } else { 0.0 }
            } else {
                0.0
            };
        }
        if k < n {
            let next = &mut tail[0];
            next.x.copy_from(&qp.c[k]);
            next.x.gemv(1.0, &qp.a[k], &kn.x, 1.0);
            next.x.gemv(1.0, &qp.b[k], &kn.u, 1.0);
        }
        eval_v(kn, qp, k);
    }
}

/// Warm start from `sol`: multipliers, and the primal values if `primal` (x_0 replaced by x0;
/// otherwise the cold-start rollout); slacks floored at `floor`, multipliers raised to at least `mu / t`.
pub(super) fn warm_start(
    ws: &mut Workspace,
    qp: &OcpQp,
    sol: &OcpQpSolution,
    floor: f64,
    mu: f64,
    primal: bool,
) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    if !primal {
        rollout(ws, qp);
    }
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        if primal {
            kn.x.copy_from(if k == 0 { &qp.x0 } else { &sol.x[k] });
        }
        if k < n {
            if primal {
                kn.u.copy_from(&sol.u[k]);
            }
            kn.pi.copy_from(&sol.pi[k]);
        }
        eval_v(kn, qp, k);
        slacks_from_v(kn, floor);
        let nu = kn.nu;
        for i in 0..kn.v.len() {
            let lam = if i < nx {
                sol.lam_x[k][i]
            } else if i < nx + nu {
                sol.lam_u[k][i - nx]
            } else {
                sol.lam_g[k][i - nx - nu]
            };
            kn.lam_u[i] = kn.has_u[i] * lam.max(mu / kn.t_u[i]);
            kn.lam_l[i] = kn.has_l[i] * (-lam).max(mu / kn.t_l[i]);
        }
        if kn.any_soft {
            for (side, lam) in [
                (&mut kn.soft_l, &mut kn.lam_l),
                (&mut kn.soft_u, &mut kn.lam_u),
            ] {
                soft_start(side, lam, 0.99, mu);
            }
        }
    }
}

/// Residuals at the iterate; also fills v, rp, rdyn and the cost gradient. Returns (stationarity,
/// dynamics + x0, inequalities, mean complementarity).
pub(super) fn residuals(ws: &mut Workspace, qp: &OcpQp) -> (f64, f64, f64, f64) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    let mut r_ineq = 0.0f64;
    let mut r_eq = 0.0f64;
    let mut r_soft = 0.0f64;
    let mut comp = 0.0;
    for k in 0..=n {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        eval_v(kn, qp, k);
        {
            let nv = kn.v.len();
            let v = &kn.v.as_slice()[..nv];
            let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
            let (lb, ub) = (&kn.lb.as_slice()[..nv], &kn.ub.as_slice()[..nv]);
            let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
            let (tl, tu) = (&kn.t_l.as_slice()[..nv], &kn.t_u.as_slice()[..nv]);
            let (sl, su) = (&kn.soft_l.s.as_slice()[..nv], &kn.soft_u.s.as_slice()[..nv]);
            let (rl, ru) = (
                &mut kn.rp_l.as_mut_slice()[..nv],
                &mut kn.rp_u.as_mut_slice()[..nv],
            );
            for i in 0..nv {
                // sides that do not exist have infinite bounds: select, never multiply by 0; the
                // slack of a hard side is 0
                rl[i] = if hl[i] > 0.0 {
                    -v[i] + tl[i] + lb[i] - sl[i]
                } else {
                    0.0
                };
                ru[i] = if hu[i] > 0.0 {
                    v[i] + tu[i] - ub[i] - su[i]
                } else {
                    0.0
                };
                comp += hl[i] * ll[i] * tl[i] + hu[i] * lu[i] * tu[i];
            }
            r_ineq = r_ineq.max(dense::amax(rl)).max(dense::amax(ru));
        }
        if kn.any_soft {
            // stationarity in the slacks, rho - lam_side - lam_s, and their complementarity
            let rows = kn.soft_rows();
            for (side, lam) in [(&mut kn.soft_l, &kn.lam_l), (&mut kn.soft_u, &kn.lam_u)] {
                for i in rows.clone() {
                    if side.rho[i] > 0.0 {
                        side.rs[i] = side.rho[i] - lam[i] - side.lam[i];
                        r_soft = r_soft.max(side.rs[i].abs());
                        comp += side.lam[i] * side.s[i];
                    }
                }
            }
        }
        // cost gradient H w + h
        copy(&mut kn.grad_x, &qp.q_vec[k]);
        mv_add(
            qp.q_mat[k].as_slice(),
            nx,
            kn.x.as_slice(),
            kn.grad_x.as_mut_slice(),
        );
        if k < n {
            let nu = kn.nu;
            copy(&mut kn.grad_u, &qp.r_vec[k]);
            if kn.r_diagonal {
                let r = qp.r_mat[k].as_slice();
                let (g, u) = (kn.grad_u.as_mut_slice(), kn.u.as_slice());
                for i in 0..nu {
                    g[i] += r[i * nu + i] * u[i];
                }
            } else {
                mv_add(
                    qp.r_mat[k].as_slice(),
                    nu,
                    kn.u.as_slice(),
                    kn.grad_u.as_mut_slice(),
                );
            }
            if !kn.s_zero {
                let sm = qp.s_mat[k].as_slice();
                mtv_add(1.0, sm, kn.u.as_slice(), kn.grad_x.as_mut_slice());
                mv_add(sm, nu, kn.x.as_slice(), kn.grad_u.as_mut_slice());
            }
            let next = &tail[0];
            copy(&mut kn.rdyn, &qp.c[k]);
            kn.ba
                .mul_add(kn.u.as_slice(), kn.x.as_slice(), kn.rdyn.as_mut_slice());
            axpy(-1.0, next.x.as_slice(), kn.rdyn.as_mut_slice());
            r_eq = r_eq.max(amax(&kn.rdyn));
        }
    }
    // stationarity: grad + A^T pi_k - pi_{k-1} + map(lam_u - lam_l), x_0 excluded
    let mut r_stat = 0.0f64;
    for k in 0..=n {
        let (head, tail) = ws.knots.split_at_mut(k);
        let kn = &mut tail[0];
        {
            let nv = kn.v.len();
            let (lu, ll) = (&kn.lam_u.as_slice()[..nv], &kn.lam_l.as_slice()[..nv]);
            let d = &mut kn.tmp_v.as_mut_slice()[..nv];
            for i in 0..nv {
                d[i] = lu[i] - ll[i];
            }
        }
        gradient_plus_bound_terms(kn, qp, k);
        if k < n {
            // tmp_u += B^T pi, tmp_x += A^T pi
            kn.ba.tr_mul_add(
                kn.pi.as_slice(),
                kn.tmp_u.as_mut_slice(),
                kn.tmp_x.as_mut_slice(),
            );
            r_stat = r_stat.max(amax(&kn.tmp_u));
        }
        if k >= 1 {
            axpy(-1.0, head[k - 1].pi.as_slice(), kn.tmp_x.as_mut_slice());
            r_stat = r_stat.max(amax(&kn.tmp_x));
        }
    }
    let mu = if ws.m > 0 { comp / ws.m as f64 } else { 0.0 };
    (r_stat.max(r_soft), r_eq, r_ineq, mu)
}

/// Newton step for the complementarity right-hand side in rc_l / rc_u, using the last factorisation,
/// with `refine` steps of iterative refinement on the LQ system. Fills dx, du, pi_new, dv, dt, dlam.
pub(super) fn solve_newton(ws: &mut Workspace, qp: &OcpQp, refine: usize) {
    let n = ws.dims.n;
    // gradients of the LQ subproblem: grad + map(G), G = lam_u - lam_l + (lam_u rp_u - rc_u)/t_u
    //                                                     - (lam_l rp_l - rc_l)/t_l
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        {
            let nv = kn.v.len();
            let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
            let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
            let (itl, itu) = (&kn.inv_t_l.as_slice()[..nv], &kn.inv_t_u.as_slice()[..nv]);
            let (rpl, rpu) = (&kn.rp_l.as_slice()[..nv], &kn.rp_u.as_slice()[..nv]);
            let (rcl, rcu) = (&kn.rc_l.as_slice()[..nv], &kn.rc_u.as_slice()[..nv]);
            let gv = &mut kn.tmp_v.as_mut_slice()[..nv];
            for i in 0..nv {
                let gu = hu[i] * (lu[i] + (lu[i] * rpu[i] - rcu[i]) * itu[i]);
                let gl = hl[i] * (ll[i] + (ll[i] * rpl[i] - rcl[i]) * itl[i]);
                gv[i] = gu - gl;
            }
            if kn.any_soft {
                // a soft side's slack eliminated: rp becomes rp - a (soft_shift)
                for i in nv - kn.ng..nv {
                    let (al, au) = (soft_shift(&kn.soft_l, i), soft_shift(&kn.soft_u, i));
                    if al != 0.0 || au != 0.0 {
                        let gu = hu[i] * (lu[i] + (lu[i] * (rpu[i] - au) - rcu[i]) * itu[i]);
                        let gl = hl[i] * (ll[i] + (ll[i] * (rpl[i] - al) - rcl[i]) * itl[i]);
                        gv[i] = gu - gl;
                    }
                }
            }
        }
        copy(&mut kn.g_x, &kn.grad_x);
        copy(&mut kn.g_u, &kn.grad_u);
        map_to_xu(
            kn.tmp_v.as_slice(),
            &qp.c_mat[k],
            &qp.d_mat[k],
            kn.g_x.as_mut_slice(),
            kn.g_u.as_mut_slice(),
        );
    }
    solve_lq(ws, true);
    if refine > 0 {
        for kn in ws.knots.iter_mut() {
            kn.g0_x.copy_from(&kn.g_x);
            kn.g0_u.copy_from(&kn.g_u);
        }
    }
    for _ in 0..refine {
        // residual of the LQ optimality conditions at (dx, du, pi_new), into g; keep the step
        for k in 0..=n {
            let (head, tail) = ws.knots.split_at_mut(k);
            let kn = &mut tail[0];
            kn.ref_dx.copy_from(&kn.dx);
            kn.ref_du.copy_from(&kn.du);
            kn.ref_pi.copy_from(&kn.pi_new);
            // rho_x = Qbar dx + Sbar^T du + g_x + A^T pi_new - pi_new_{k-1}
            kn.g_x.copy_from(&kn.g0_x);
            kn.g_u.copy_from(&kn.g0_u);
            kn.g_x.gemv(1.0, &kn.hbar_q, &kn.dx, 1.0);
            if k < n {
                kn.g_x.gemv_tr(1.0, &kn.hbar_s, &kn.du, 1.0);
                kn.g_x.gemv_tr(1.0, &qp.a[k], &kn.pi_new, 1.0);
                kn.g_u.gemv(1.0, &kn.hbar_s, &kn.dx, 1.0);
                kn.g_u.gemv(1.0, &kn.hbar_r, &kn.du, 1.0);
                kn.g_u.gemv_tr(1.0, &qp.b[k], &kn.pi_new, 1.0);
            }
            if k >= 1 {
                kn.g_x -= &head[k - 1].pi_new;
            }
        }
        solve_lq(ws, false);
        for kn in ws.knots.iter_mut() {
            kn.dx += &kn.ref_dx;
            kn.du += &kn.ref_du;
            kn.pi_new += &kn.ref_pi;
        }
    }
    // steps of slacks and multipliers
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        stack_value_vector(&mut kn.dv, &kn.dx, &kn.du, &qp.c_mat[k], &qp.d_mat[k]);
        let nv = kn.v.len();
        let dv = &kn.dv.as_slice()[..nv];
        let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
        let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
        let (itl, itu) = (&kn.inv_t_l.as_slice()[..nv], &kn.inv_t_u.as_slice()[..nv]);
        let (rpl, rpu) = (&kn.rp_l.as_slice()[..nv], &kn.rp_u.as_slice()[..nv]);
        let (rcl, rcu) = (&kn.rc_l.as_slice()[..nv], &kn.rc_u.as_slice()[..nv]);
        let (dtl, dtu) = (
            &mut kn.dt_l.as_mut_slice()[..nv],
            &mut kn.dt_u.as_mut_slice()[..nv],
        );
        let (dll, dlu) = (
            &mut kn.dlam_l.as_mut_slice()[..nv],
            &mut kn.dlam_u.as_mut_slice()[..nv],
        );
        for i in 0..nv {
            dtl[i] = hl[i] * (-rpl[i] + dv[i]);
            dtu[i] = hu[i] * (-rpu[i] - dv[i]);
            dll[i] = hl[i] * (-rcl[i] - ll[i] * dtl[i]) * itl[i];
            dlu[i] = hu[i] * (-rcu[i] - lu[i] * dtu[i]) * itu[i];
        }
        if kn.any_soft {
            // soft sides: dlam from the shifted rp, then the slack's steps and the true dt
            for (side, dt, dlam, lam, it, rc) in [
                (&mut kn.soft_l, dtl, dll, ll, itl, rcl),
                (&mut kn.soft_u, dtu, dlu, lu, itu, rcu),
            ] {
                for i in nv - kn.ng..nv {
                    if side.rho[i] > 0.0 {
                        let a = soft_shift(side, i);
                        dlam[i] = (-rc[i] - lam[i] * (dt[i] + a)) * it[i];
                        side.ds[i] = a + side.s[i] / side.lam[i] * dlam[i];
                        dt[i] += side.ds[i];
                        side.dlam[i] = side.rs[i] - dlam[i];
                    }
                }
            }
        }
    }
}

/// The shift `a` of a soft side's primal residual once its slack is eliminated from the Newton system:
/// ds = a + s / lam_s dlam with a = (-rc_s - s rs) / lam_s (0 for a hard side).
#[inline]
fn soft_shift(side: &SoftSide, i: usize) -> f64 {
    if side.rho[i] > 0.0 {
        (-side.rc[i] - side.s[i] * side.rs[i]) / side.lam[i]
    } else {
        0.0
    }
}

/// Largest step in (0, cap] keeping every slack and multiplier nonnegative.
pub(super) fn step_length(ws: &Workspace, cap: f64) -> f64 {
    let mut a = cap;
    for kn in &ws.knots {
        a = max_step(&kn.t_l, &kn.dt_l, a);
        a = max_step(&kn.t_u, &kn.dt_u, a);
        a = max_step(&kn.lam_l, &kn.dlam_l, a);
        a = max_step(&kn.lam_u, &kn.dlam_u, a);
        if kn.any_soft {
            let rows = kn.soft_rows();
            for side in [&kn.soft_l, &kn.soft_u] {
                a = max_step_in(
                    &side.s.as_slice()[rows.clone()],
                    &side.ds.as_slice()[rows.clone()],
                    a,
                );
                a = max_step_in(
                    &side.lam.as_slice()[rows.clone()],
                    &side.dlam.as_slice()[rows.clone()],
                    a,
                );
            }
        }
    }
    a
}

pub(super) fn take_step(ws: &mut Workspace, alpha: f64) {
    let n = ws.dims.n;
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        if k >= 1 {
            kn.x.axpy(alpha, &kn.dx, 1.0);
        }
        if k < n {
            kn.u.axpy(alpha, &kn.du, 1.0);
            // pi += alpha (pi_new - pi)
            kn.pi.axpy(alpha, &kn.pi_new, 1.0 - alpha);
        }
        // steps of sides that do not exist are zero, so every entry can be updated
        kn.t_l.axpy(alpha, &kn.dt_l, 1.0);
        kn.t_u.axpy(alpha, &kn.dt_u, 1.0);
        kn.lam_l.axpy(alpha, &kn.dlam_l, 1.0);
        kn.lam_u.axpy(alpha, &kn.dlam_u, 1.0);
        if kn.any_soft {
            let rows = kn.soft_rows();
            for side in [&mut kn.soft_l, &mut kn.soft_u] {
                for i in rows.clone() {
                    side.s[i] += alpha * side.ds[i];
                    side.lam[i] += alpha * side.dlam[i];
                }
            }
        }
    }
}

/// Largest step in (0, alpha] keeping z + a dz >= 0 (steps of sides that do not exist are zero).
/// The ratio is divided out only where the current step would cross zero, which is rare.
pub(super) fn max_step(z: &DVector<f64>, dz: &DVector<f64>, alpha: f64) -> f64 {
    max_step_in(z.as_slice(), dz.as_slice(), alpha)
}

/// `max_step` on slices.
fn max_step_in(z: &[f64], dz: &[f64], alpha: f64) -> f64 {
    let mut a = alpha;
    for (&zi, &di) in z.iter().zip(dz) {
        if zi + a * di < 0.0 {
            a = -zi / di;
        }
    }
    a
}

pub(super) fn write_solution(ws: &Workspace, sol: &mut OcpQpSolution) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    for (k, kn) in ws.knots.iter().enumerate() {
        sol.x[k].copy_from(&kn.x);
        let nu = kn.nu;
        for i in 0..kn.v.len() {
            let lam = kn.has_u[i] * kn.lam_u[i] - kn.has_l[i] * kn.lam_l[i];
            if i < nx {
                sol.lam_x[k][i] = if k == 0 { 0.0 } else { lam };
            } else if i < nx + nu {
                sol.lam_u[k][i - nx] = lam;
            } else {
                sol.lam_g[k][i - nx - nu] = lam;
            }
        }
        if k < n {
            sol.u[k].copy_from(&kn.u);
            sol.pi[k].copy_from(&kn.pi);
        }
    }
}
