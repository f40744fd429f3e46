//! `RiccatiBackend`: a primal-dual interior point (Mehrotra predictor-corrector) for the OCP-structured
//! QP, whose Newton system is solved by a backward Riccati recursion and a forward pass over the knots,
//! so one iteration costs O(N (nx + nu)^3) with small dense blocks instead of a sparse LDL^T.
//!
//! Every bound side (x_lb, x_ub, u_lb, u_ub, g_lb, g_ub) that is finite becomes an inequality with a slack
//! t >= 0 and a multiplier lam >= 0. Eliminating slacks and multipliers from the Newton system leaves an
//! equality-constrained LQ problem with the barrier terms lam/t added to the stage Hessians; its
//! Riccati factorisation is computed once per iteration and reused by the predictor and the corrector.
//! Cholesky pivots of the control blocks are floored (`reg_floor`), so a singular block cannot stop the
//! recursion. All buffers live in a workspace built once per `OcpDims`: no allocation per solve.
use super::ocp_qp::{OcpDims, OcpQp, OcpQpSolution, QpBackend, QpDataError, QpStatus};
use super::QpSettingsError;
use nalgebra::{DMatrix, DVector};
use std::time::Instant;

/// Settings of the Riccati interior point, with the default of each field.
#[derive(Clone, Debug, PartialEq)]
pub struct RiccatiSettings {
    /// maximum interior-point iterations (default 50)
    pub max_iter: usize,
    /// wall-clock limit per solve in seconds, `f64::INFINITY` for none (default infinity)
    pub time_limit_s: f64,
    /// stop when the stationarity, equality and inequality residuals (inf-norm, relative to
    /// 1 + size of the cost data / of x0 and c) are below this (default 1e-9) ...
    pub tol: f64,
    /// ... and the mean complementarity lam^T t / m is below this (default 1e-11; the primal error at
    /// a weakly active bound goes like sqrt(mu), so this decides the accuracy of the solution)
    pub tol_comp: f64,
    /// accept the iterate as `ReducedAccuracy` at the iteration limit or a stall if within this (default 1e-5)
    pub reduced_tol: f64,
    /// floor on the Cholesky pivots of the control blocks (default 1e-10)
    pub reg_floor: f64,
    /// fraction of the step to the boundary (default 0.995)
    pub fraction_to_boundary: f64,
    /// start from the primal and dual values found in the solution buffer (default true). If that
    /// solve fails the backend retries once from a cold start.
    pub warm_start: bool,
    /// iterative-refinement steps on the corrector's Newton system (default 1): the barrier terms of
    /// nearly active bounds make the blocks ill-conditioned, refinement keeps the residuals falling
    pub refine_steps: usize,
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
            time_limit_s: f64::INFINITY,
            tol: 1e-9,
            tol_comp: 1e-11,
            reduced_tol: 1e-5,
            reg_floor: 1e-10,
            fraction_to_boundary: 0.995,
            warm_start: true,
            refine_steps: 1,
            warm_start_floor: 1e-2,
            warm_start_mu: 1e-4,
        }
    }
}

impl RiccatiSettings {
    pub fn validate(&self) -> Result<(), QpSettingsError> {
        let bad = |name, value, why| Err(QpSettingsError { name, value, why });
        if self.max_iter == 0 {
            return bad("max_iter", 0.0, "must be at least 1");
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
        if !(self.fraction_to_boundary > 0.5 && self.fraction_to_boundary < 1.0) {
            return bad(
                "fraction_to_boundary",
                self.fraction_to_boundary,
                "must be in (0.5, 1)",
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
    /// final residuals: stationarity, equalities, inequalities, mean complementarity
    pub res_stat: f64,
    pub res_eq: f64,
    pub res_ineq: f64,
    pub mu: f64,
    /// number of Cholesky pivots raised to the floor in the last factorisation
    pub floored_pivots: usize,
}

/// Per-knot buffers. The "value vector" of knot k is v = [x_k; u_k; C_k x_k + D_k u_k] (no u at k = N);
/// every entry of v may have a lower and an upper side.
struct Knot {
    nu: usize,
    ng: usize,
    // bounds on v and which sides exist (1.0 / 0.0)
    lb: DVector<f64>,
    ub: DVector<f64>,
    has_l: DVector<f64>,
    has_u: DVector<f64>,
    // iterate
    x: DVector<f64>,
    u: DVector<f64>,
    pi: DVector<f64>, // multiplier of the dynamics k -> k+1 (k < N)
    lam_l: DVector<f64>,
    lam_u: DVector<f64>,
    t_l: DVector<f64>,
    t_u: DVector<f64>,
    // residuals
    v: DVector<f64>,
    rp_l: DVector<f64>,
    rp_u: DVector<f64>,
    rdyn: DVector<f64>,
    /// H w + h (the gradient of the cost at the iterate, no multipliers)
    grad_x: DVector<f64>,
    grad_u: DVector<f64>,
    // Newton system
    hbar_q: DMatrix<f64>,
    hbar_s: DMatrix<f64>,
    hbar_r: DMatrix<f64>,
    g_x: DVector<f64>,
    g_u: DVector<f64>,
    p_mat: DMatrix<f64>,
    p_vec: DVector<f64>,
    pa: DMatrix<f64>,
    pb: DMatrix<f64>,
    huu_chol: DMatrix<f64>,
    hux: DMatrix<f64>,
    k_mat: DMatrix<f64>,
    kff: DVector<f64>,
    // steps
    dx: DVector<f64>,
    du: DVector<f64>,
    pi_new: DVector<f64>,
    dv: DVector<f64>,
    dlam_l: DVector<f64>,
    dlam_u: DVector<f64>,
    dt_l: DVector<f64>,
    dt_u: DVector<f64>,
    // step saved during iterative refinement
    ref_dx: DVector<f64>,
    ref_du: DVector<f64>,
    ref_pi: DVector<f64>,
    g0_x: DVector<f64>,
    g0_u: DVector<f64>,
    // affine (predictor) steps of t and lam, kept for the corrector
    aff_dt_l: DVector<f64>,
    aff_dt_u: DVector<f64>,
    aff_dlam_l: DVector<f64>,
    aff_dlam_u: DVector<f64>,
    // complementarity right-hand side
    rc_l: DVector<f64>,
    rc_u: DVector<f64>,
    // scratch
    tmp_x: DVector<f64>,
    tmp_x2: DVector<f64>,
    tmp_u: DVector<f64>,
    tmp_v: DVector<f64>,
    tmp_g: DVector<f64>,
    tmp_gx: DMatrix<f64>,
}

impl Knot {
    fn new(nx: usize, nu: usize, ng: usize, has_next: bool) -> Knot {
        let nv = nx + nu + ng;
        let z = |n: usize| DVector::zeros(n);
        let m = |r: usize, c: usize| DMatrix::zeros(r, c);
        let nxp = if has_next { nx } else { 0 };
        Knot {
            nu,
            ng,
            lb: z(nv),
            ub: z(nv),
            has_l: z(nv),
            has_u: z(nv),
            x: z(nx),
            u: z(nu),
            pi: z(nxp),
            lam_l: z(nv),
            lam_u: z(nv),
            t_l: DVector::from_element(nv, 1.0),
            t_u: DVector::from_element(nv, 1.0),
            v: z(nv),
            rp_l: z(nv),
            rp_u: z(nv),
            rdyn: z(nxp),
            grad_x: z(nx),
            grad_u: z(nu),
            hbar_q: m(nx, nx),
            hbar_s: m(nu, nx),
            hbar_r: m(nu, nu),
            g_x: z(nx),
            g_u: z(nu),
            p_mat: m(nx, nx),
            p_vec: z(nx),
            pa: m(nx, nx),
            pb: m(nx, nu),
            huu_chol: m(nu, nu),
            hux: m(nu, nx),
            k_mat: m(nu, nx),
            kff: z(nu),
            dx: z(nx),
            du: z(nu),
            pi_new: z(nxp),
            ref_dx: z(nx),
            ref_du: z(nu),
            ref_pi: z(nxp),
            g0_x: z(nx),
            g0_u: z(nu),
            dv: z(nv),
            dlam_l: z(nv),
            dlam_u: z(nv),
            dt_l: z(nv),
            dt_u: z(nv),
            aff_dt_l: z(nv),
            aff_dt_u: z(nv),
            aff_dlam_l: z(nv),
            aff_dlam_u: z(nv),
            rc_l: z(nv),
            rc_u: z(nv),
            tmp_x: z(nx),
            tmp_x2: z(nx),
            tmp_u: z(nu),
            tmp_v: z(nv),
            tmp_g: z(ng),
            tmp_gx: m(ng, nx),
        }
    }
}

struct Workspace {
    dims: OcpDims,
    knots: Vec<Knot>,
    /// number of inequality sides that exist
    m: usize,
}

impl Workspace {
    fn new(dims: &OcpDims) -> Workspace {
        let knots = (0..=dims.n)
            .map(|k| {
                let nu = if k < dims.n { dims.nu } else { 0 };
                Knot::new(dims.nx, nu, dims.ng[k], k < dims.n)
            })
            .collect();
        Workspace {
            dims: dims.clone(),
            knots,
            m: 0,
        }
    }
}

/// In-place Cholesky (lower triangle) with pivots floored at `floor`; returns how many were floored.
fn chol_floor(a: &mut DMatrix<f64>, floor: f64) -> usize {
    let n = a.nrows();
    let mut floored = 0;
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > floor) {
            // also catches NaN
            d = floor;
            floored += 1;
        }
        let ljj = d.sqrt();
        a[(j, j)] = ljj;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / ljj;
        }
    }
    floored
}

/// Solve L L^T y = b in place (L from `chol_floor`, lower triangle).
fn chol_solve_in_place(l: &DMatrix<f64>, b: &mut [f64]) {
    let n = l.nrows();
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[(i, k)] * b[k];
        }
        b[i] = s / l[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[(k, i)] * b[k];
        }
        b[i] = s / l[(i, i)];
    }
}

fn amax(v: &DVector<f64>) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

/// Largest step in (0, 1] keeping z + a dz >= 0 where `has` is 1.
fn max_step(z: &DVector<f64>, dz: &DVector<f64>, has: &DVector<f64>, mut alpha: f64) -> f64 {
    for i in 0..z.len() {
        if has[i] > 0.0 && dz[i] < 0.0 {
            alpha = alpha.min(-z[i] / dz[i]);
        }
    }
    alpha
}

/// The Riccati interior point behind `QpBackend`.
pub struct RiccatiBackend {
    settings: RiccatiSettings,
    ws: Option<Workspace>,
    info: RiccatiInfo,
    last_error: Option<QpDataError>,
}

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
        let warm = self.settings.warm_start && warm_ok && solution_is_finite(sol);
        let mut status = self.run(qp, sol, if warm { Start::Warm } else { Start::Cold });
        self.info.warm_started = warm;
        if warm && !status.is_usable() && status != QpStatus::MaxTime {
            let its = self.info.iterations;
            status = self.run(qp, sol, Start::Cold);
            self.info.iterations += its;
            self.info.warm_started = false;
            self.info.cold_retry = true;
        }
        sol.iterations = self.info.iterations;
        Ok(status)
    }

    fn run(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution, start: Start) -> QpStatus {
        let t0 = Instant::now();
        let s = self.settings.clone();
        let ws = self.ws.as_mut().expect("workspace built");
        load_bounds(ws, qp);
        match start {
            Start::Cold => cold_start(ws, qp),
            Start::Warm => warm_start(ws, qp, sol, s.warm_start_floor, s.warm_start_mu),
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
        for it in 0..s.max_iter {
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
            // predictor
            self.info.floored_pivots = factorise(ws, qp, s.reg_floor);
            for kn in ws.knots.iter_mut() {
                for i in 0..kn.v.len() {
                    kn.rc_l[i] = kn.has_l[i] * kn.lam_l[i] * kn.t_l[i];
                    kn.rc_u[i] = kn.has_u[i] * kn.lam_u[i] * kn.t_u[i];
                }
            }
            solve_newton(ws, qp, 0);
            let alpha_aff = step_length(ws, 1.0);
            let mu_aff = if ws.m > 0 {
                let mut sum = 0.0;
                for kn in ws.knots.iter() {
                    for i in 0..kn.v.len() {
                        sum += kn.has_l[i]
                            * (kn.t_l[i] + alpha_aff * kn.dt_l[i])
                            * (kn.lam_l[i] + alpha_aff * kn.dlam_l[i]);
                        sum += kn.has_u[i]
                            * (kn.t_u[i] + alpha_aff * kn.dt_u[i])
                            * (kn.lam_u[i] + alpha_aff * kn.dlam_u[i]);
                    }
                }
                sum / ws.m as f64
            } else {
                0.0
            };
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
                for i in 0..kn.v.len() {
                    kn.rc_l[i] = kn.has_l[i]
                        * (kn.lam_l[i] * kn.t_l[i] + kn.aff_dt_l[i] * kn.aff_dlam_l[i]
                            - sigma * mu);
                    kn.rc_u[i] = kn.has_u[i]
                        * (kn.lam_u[i] * kn.t_u[i] + kn.aff_dt_u[i] * kn.aff_dlam_u[i]
                            - sigma * mu);
                }
            }
            solve_newton(ws, qp, s.refine_steps);
            let alpha =
                (s.fraction_to_boundary * step_length(ws, 1.0 / s.fraction_to_boundary)).min(1.0);
            if !alpha.is_finite() {
                status = QpStatus::NumericalError;
                break;
            }
            take_step(ws, alpha);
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
            if ok(s.tol, s.tol_comp) {
                status = QpStatus::Solved;
            } else if ok(s.reduced_tol, s.reduced_tol) {
                status = QpStatus::ReducedAccuracy;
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

fn solution_is_finite(sol: &OcpQpSolution) -> bool {
    let fin = |v: &[DVector<f64>]| v.iter().all(|e| e.iter().all(|x| x.is_finite()));
    fin(&sol.x)
        && fin(&sol.u)
        && fin(&sol.pi)
        && fin(&sol.lam_x)
        && fin(&sol.lam_u)
        && fin(&sol.lam_g)
}

/// Copy the bounds of `qp` into the value-vector layout and count the sides.
fn load_bounds(ws: &mut Workspace, qp: &OcpQp) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    let mut m = 0;
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        let nu = kn.nu;
        for i in 0..nx {
            let (l, u) = if k >= 1 {
                (qp.x_lb[k][i], qp.x_ub[k][i])
            } else {
                (f64::NEG_INFINITY, f64::INFINITY)
            };
            kn.lb[i] = l;
            kn.ub[i] = u;
        }
        if k < n {
            for i in 0..nu {
                kn.lb[nx + i] = qp.u_lb[k][i];
                kn.ub[nx + i] = qp.u_ub[k][i];
            }
        }
        for i in 0..kn.ng {
            kn.lb[nx + nu + i] = qp.g_lb[k][i];
            kn.ub[nx + nu + i] = qp.g_ub[k][i];
        }
        for i in 0..kn.v.len() {
            kn.has_l[i] = f64::from(u8::from(kn.lb[i].is_finite()));
            kn.has_u[i] = f64::from(u8::from(kn.ub[i].is_finite()));
            m += (kn.has_l[i] + kn.has_u[i]) as usize;
        }
    }
    ws.m = m;
}

/// v = [x; u; C x + D u] at knot k.
fn eval_v(kn: &mut Knot, qp: &OcpQp, k: usize, nx: usize) {
    let nu = kn.nu;
    kn.v.rows_mut(0, nx).copy_from(&kn.x);
    if nu > 0 {
        kn.v.rows_mut(nx, nu).copy_from(&kn.u);
    }
    if kn.ng > 0 {
        kn.tmp_g.gemv(1.0, &qp.c_mat[k], &kn.x, 0.0);
        if nu > 0 {
            kn.tmp_g.gemv(1.0, &qp.d_mat[k], &kn.u, 1.0);
        }
        kn.v.rows_mut(nx + nu, kn.ng).copy_from(&kn.tmp_g);
    }
}

/// Set slacks from the current v: t = max(distance to the bound, floor); sides that do not exist get 1.
fn slacks_from_v(kn: &mut Knot, floor: f64) {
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
/// multipliers 1.
fn cold_start(ws: &mut Workspace, qp: &OcpQp) {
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
            kn.pi.fill(0.0);
        }
        eval_v(kn, qp, k, nx);
        slacks_from_v(kn, 1.0);
        for i in 0..kn.v.len() {
            kn.lam_l[i] = kn.has_l[i];
            kn.lam_u[i] = kn.has_u[i];
        }
    }
}

/// Warm start from `sol` (x_0 replaced by x0); slacks floored at `floor`, multipliers raised to at
/// least `mu / t`.
fn warm_start(ws: &mut Workspace, qp: &OcpQp, sol: &OcpQpSolution, floor: f64, mu: f64) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        kn.x.copy_from(if k == 0 { &qp.x0 } else { &sol.x[k] });
        if k < n {
            kn.u.copy_from(&sol.u[k]);
            kn.pi.copy_from(&sol.pi[k]);
        }
        eval_v(kn, qp, k, nx);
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
    }
}

/// Residuals at the iterate; also fills v, rp, rdyn and the cost gradient. Returns (stationarity,
/// dynamics + x0, inequalities, mean complementarity).
fn residuals(ws: &mut Workspace, qp: &OcpQp) -> (f64, f64, f64, f64) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    let mut r_ineq = 0.0f64;
    let mut r_eq = 0.0f64;
    let mut comp = 0.0;
    for k in 0..=n {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        eval_v(kn, qp, k, nx);
        for i in 0..kn.v.len() {
            kn.rp_l[i] = kn.has_l[i] * (-kn.v[i] + kn.t_l[i] + kn.lb[i]);
            kn.rp_u[i] = kn.has_u[i] * (kn.v[i] + kn.t_u[i] - kn.ub[i]);
            if kn.has_l[i] == 0.0 {
                kn.rp_l[i] = 0.0;
            }
            if kn.has_u[i] == 0.0 {
                kn.rp_u[i] = 0.0;
            }
            r_ineq = r_ineq.max(kn.rp_l[i].abs()).max(kn.rp_u[i].abs());
            comp += kn.has_l[i] * kn.lam_l[i] * kn.t_l[i] + kn.has_u[i] * kn.lam_u[i] * kn.t_u[i];
        }
        // cost gradient H w + h
        kn.grad_x.copy_from(&qp.q_vec[k]);
        kn.grad_x.gemv(1.0, &qp.q_mat[k], &kn.x, 1.0);
        if k < n {
            kn.grad_x.gemv_tr(1.0, &qp.s_mat[k], &kn.u, 1.0);
            kn.grad_u.copy_from(&qp.r_vec[k]);
            kn.grad_u.gemv(1.0, &qp.r_mat[k], &kn.u, 1.0);
            kn.grad_u.gemv(1.0, &qp.s_mat[k], &kn.x, 1.0);
            let next = &tail[0];
            kn.rdyn.copy_from(&qp.c[k]);
            kn.rdyn.gemv(1.0, &qp.a[k], &kn.x, 1.0);
            kn.rdyn.gemv(1.0, &qp.b[k], &kn.u, 1.0);
            kn.rdyn -= &next.x;
            r_eq = r_eq.max(amax(&kn.rdyn));
        }
    }
    // stationarity: grad + A^T pi_k - pi_{k-1} + map(lam_u - lam_l), x_0 excluded
    let mut r_stat = 0.0f64;
    for k in 0..=n {
        let (head, tail) = ws.knots.split_at_mut(k);
        let kn = &mut tail[0];
        let nu = kn.nu;
        for i in 0..kn.v.len() {
            kn.tmp_v[i] = kn.lam_u[i] - kn.lam_l[i];
        }
        // x part
        kn.tmp_x.copy_from(&kn.grad_x);
        kn.tmp_x += kn.tmp_v.rows(0, nx);
        if kn.ng > 0 {
            kn.tmp_x
                .gemv_tr(1.0, &qp.c_mat[k], &kn.tmp_v.rows(nx + nu, kn.ng), 1.0);
        }
        if k < n {
            kn.tmp_x.gemv_tr(1.0, &qp.a[k], &kn.pi, 1.0);
        }
        if k >= 1 {
            kn.tmp_x -= &head[k - 1].pi;
            r_stat = r_stat.max(amax(&kn.tmp_x));
        }
        if k < n {
            kn.tmp_u.copy_from(&kn.grad_u);
            kn.tmp_u += kn.tmp_v.rows(nx, nu);
            if kn.ng > 0 {
                kn.tmp_u
                    .gemv_tr(1.0, &qp.d_mat[k], &kn.tmp_v.rows(nx + nu, kn.ng), 1.0);
            }
            kn.tmp_u.gemv_tr(1.0, &qp.b[k], &kn.pi, 1.0);
            r_stat = r_stat.max(amax(&kn.tmp_u));
        }
    }
    let mu = if ws.m > 0 { comp / ws.m as f64 } else { 0.0 };
    (r_stat, r_eq, r_ineq, mu)
}

/// Condensed Hessians with the barrier terms, and the Riccati factorisation (P_k, K_k, chol(Huu_k)).
/// Returns the number of floored pivots.
fn factorise(ws: &mut Workspace, qp: &OcpQp, floor: f64) -> usize {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        let nu = kn.nu;
        // diag of the barrier in v-space, into tmp_v
        for i in 0..kn.v.len() {
            kn.tmp_v[i] =
                kn.has_l[i] * kn.lam_l[i] / kn.t_l[i] + kn.has_u[i] * kn.lam_u[i] / kn.t_u[i];
        }
        kn.hbar_q.copy_from(&qp.q_mat[k]);
        for i in 0..nx {
            kn.hbar_q[(i, i)] += kn.tmp_v[i];
        }
        if nu > 0 {
            kn.hbar_s.copy_from(&qp.s_mat[k]);
            kn.hbar_r.copy_from(&qp.r_mat[k]);
            for i in 0..nu {
                kn.hbar_r[(i, i)] += kn.tmp_v[nx + i];
            }
        }
        if kn.ng > 0 {
            // tmp_gx = diag(d_g) C
            kn.tmp_gx.copy_from(&qp.c_mat[k]);
            for r in 0..kn.ng {
                let d = kn.tmp_v[nx + nu + r];
                kn.tmp_gx.row_mut(r).scale_mut(d);
            }
            kn.hbar_q.gemm_tr(1.0, &qp.c_mat[k], &kn.tmp_gx, 1.0);
            if nu > 0 {
                kn.hbar_s.gemm_tr(1.0, &qp.d_mat[k], &kn.tmp_gx, 1.0);
                // R += D^T diag(d) D, column by column
                for j in 0..nu {
                    for i in 0..nu {
                        let mut s = 0.0;
                        for r in 0..kn.ng {
                            s += qp.d_mat[k][(r, i)] * kn.tmp_v[nx + nu + r] * qp.d_mat[k][(r, j)];
                        }
                        kn.hbar_r[(i, j)] += s;
                    }
                }
            }
        }
    }
    // backward recursion
    let mut floored = 0;
    {
        let kn = &mut ws.knots[n];
        kn.p_mat.copy_from(&kn.hbar_q);
    }
    for k in (0..n).rev() {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        let p_next = &tail[0].p_mat;
        kn.pa.gemm(1.0, p_next, &qp.a[k], 0.0);
        kn.pb.gemm(1.0, p_next, &qp.b[k], 0.0);
        // Huu = Rbar + B^T P B
        kn.huu_chol.copy_from(&kn.hbar_r);
        kn.huu_chol.gemm_tr(1.0, &qp.b[k], &kn.pb, 1.0);
        // Hux = Sbar + B^T P A
        kn.hux.copy_from(&kn.hbar_s);
        kn.hux.gemm_tr(1.0, &qp.b[k], &kn.pa, 1.0);
        floored += chol_floor(&mut kn.huu_chol, floor);
        // K = -Huu^-1 Hux
        kn.k_mat.copy_from(&kn.hux);
        for j in 0..nx {
            chol_solve_in_place(&kn.huu_chol, kn.k_mat.column_mut(j).as_mut_slice());
        }
        kn.k_mat.neg_mut();
        if k >= 1 {
            // P = Qbar + A^T P A + Hux^T K, symmetrised
            kn.p_mat.copy_from(&kn.hbar_q);
            kn.p_mat.gemm_tr(1.0, &qp.a[k], &kn.pa, 1.0);
            kn.p_mat.gemm_tr(1.0, &kn.hux, &kn.k_mat, 1.0);
            for j in 0..nx {
                for i in 0..j {
                    let s = 0.5 * (kn.p_mat[(i, j)] + kn.p_mat[(j, i)]);
                    kn.p_mat[(i, j)] = s;
                    kn.p_mat[(j, i)] = s;
                }
            }
        }
    }
    floored
}

/// Newton step for the complementarity right-hand side in rc_l / rc_u, using the last factorisation,
/// with `refine` steps of iterative refinement on the LQ system. Fills dx, du, pi_new, dv, dt, dlam.
fn solve_newton(ws: &mut Workspace, qp: &OcpQp, refine: usize) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    // gradients of the LQ subproblem: grad + map(G), G = lam_u - lam_l + (lam_u rp_u - rc_u)/t_u
    //                                                     - (lam_l rp_l - rc_l)/t_l
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        let nu = kn.nu;
        for i in 0..kn.v.len() {
            let gu =
                kn.has_u[i] * (kn.lam_u[i] + (kn.lam_u[i] * kn.rp_u[i] - kn.rc_u[i]) / kn.t_u[i]);
            let gl =
                kn.has_l[i] * (kn.lam_l[i] + (kn.lam_l[i] * kn.rp_l[i] - kn.rc_l[i]) / kn.t_l[i]);
            kn.tmp_v[i] = gu - gl;
        }
        kn.g_x.copy_from(&kn.grad_x);
        kn.g_x += kn.tmp_v.rows(0, nx);
        if kn.ng > 0 {
            kn.g_x
                .gemv_tr(1.0, &qp.c_mat[k], &kn.tmp_v.rows(nx + nu, kn.ng), 1.0);
        }
        if nu > 0 {
            kn.g_u.copy_from(&kn.grad_u);
            kn.g_u += kn.tmp_v.rows(nx, nu);
            if kn.ng > 0 {
                kn.g_u
                    .gemv_tr(1.0, &qp.d_mat[k], &kn.tmp_v.rows(nx + nu, kn.ng), 1.0);
            }
        }
    }
    solve_lq(ws, qp, true);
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
        solve_lq(ws, qp, false);
        for kn in ws.knots.iter_mut() {
            kn.dx += &kn.ref_dx;
            kn.du += &kn.ref_du;
            kn.pi_new += &kn.ref_pi;
        }
    }
    // steps of slacks and multipliers
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        let nu = kn.nu;
        // dv = [dx; du; C dx + D du]
        kn.dv.rows_mut(0, nx).copy_from(&kn.dx);
        if nu > 0 {
            kn.dv.rows_mut(nx, nu).copy_from(&kn.du);
        }
        if kn.ng > 0 {
            kn.tmp_g.gemv(1.0, &qp.c_mat[k], &kn.dx, 0.0);
            if nu > 0 {
                kn.tmp_g.gemv(1.0, &qp.d_mat[k], &kn.du, 1.0);
            }
            kn.dv.rows_mut(nx + nu, kn.ng).copy_from(&kn.tmp_g);
        }
        for i in 0..kn.v.len() {
            kn.dt_l[i] = kn.has_l[i] * (-kn.rp_l[i] + kn.dv[i]);
            kn.dt_u[i] = kn.has_u[i] * (-kn.rp_u[i] - kn.dv[i]);
            kn.dlam_l[i] = kn.has_l[i] * (-kn.rc_l[i] - kn.lam_l[i] * kn.dt_l[i]) / kn.t_l[i];
            kn.dlam_u[i] = kn.has_u[i] * (-kn.rc_u[i] - kn.lam_u[i] * kn.dt_u[i]) / kn.t_u[i];
        }
    }
}

/// Solve the LQ subproblem min sum 1/2 w^T Hbar w + g^T w s.t. dx_{k+1} = A dx + B du + e_k, dx_0 = 0,
/// with the factorisation in the workspace; e_k = rdyn_k if `with_dynamics_residual`, else 0.
/// Writes dx, du and the multipliers pi_new (= P_{k+1} dx_{k+1} + p_{k+1}).
fn solve_lq(ws: &mut Workspace, qp: &OcpQp, with_dynamics_residual: bool) {
    let n = ws.dims.n;
    // backward: p_N = g_x,N; hu = g_u + B^T (P e + p), hx = g_x + A^T (P e + p), kff = -Huu^-1 hu,
    // p_k = hx + Hux^T kff
    {
        let kn = &mut ws.knots[n];
        kn.p_vec.copy_from(&kn.g_x);
    }
    for k in (0..n).rev() {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        let next = &tail[0];
        kn.tmp_x.copy_from(&next.p_vec);
        if with_dynamics_residual {
            kn.tmp_x.gemv(1.0, &next.p_mat, &kn.rdyn, 1.0);
        }
        kn.kff.copy_from(&kn.g_u);
        kn.kff.gemv_tr(1.0, &qp.b[k], &kn.tmp_x, 1.0);
        chol_solve_in_place(&kn.huu_chol, kn.kff.as_mut_slice());
        kn.kff.neg_mut();
        if k >= 1 {
            kn.p_vec.copy_from(&kn.g_x);
            kn.p_vec.gemv_tr(1.0, &qp.a[k], &kn.tmp_x, 1.0);
            kn.p_vec.gemv_tr(1.0, &kn.hux, &kn.kff, 1.0);
        }
    }
    // forward
    ws.knots[0].dx.fill(0.0);
    for k in 0..n {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        kn.du.copy_from(&kn.kff);
        kn.du.gemv(1.0, &kn.k_mat, &kn.dx, 1.0);
        let next = &mut tail[0];
        if with_dynamics_residual {
            next.dx.copy_from(&kn.rdyn);
        } else {
            next.dx.fill(0.0);
        }
        next.dx.gemv(1.0, &qp.a[k], &kn.dx, 1.0);
        next.dx.gemv(1.0, &qp.b[k], &kn.du, 1.0);
        kn.pi_new.copy_from(&next.p_vec);
        kn.pi_new.gemv(1.0, &next.p_mat, &next.dx, 1.0);
    }
}

/// Largest step in (0, cap] keeping every slack and multiplier nonnegative.
fn step_length(ws: &Workspace, cap: f64) -> f64 {
    let mut a = cap;
    for kn in &ws.knots {
        a = max_step(&kn.t_l, &kn.dt_l, &kn.has_l, a);
        a = max_step(&kn.t_u, &kn.dt_u, &kn.has_u, a);
        a = max_step(&kn.lam_l, &kn.dlam_l, &kn.has_l, a);
        a = max_step(&kn.lam_u, &kn.dlam_u, &kn.has_u, a);
    }
    a
}

fn take_step(ws: &mut Workspace, alpha: f64) {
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
        for i in 0..kn.v.len() {
            if kn.has_l[i] > 0.0 {
                kn.t_l[i] += alpha * kn.dt_l[i];
                kn.lam_l[i] += alpha * kn.dlam_l[i];
            }
            if kn.has_u[i] > 0.0 {
                kn.t_u[i] += alpha * kn.dt_u[i];
                kn.lam_u[i] += alpha * kn.dlam_u[i];
            }
        }
    }
}

/// Farkas test on the current multipliers: y = (pi, lam) / scale with A^T y ~ 0 (the stationarity of
/// the constraints alone) and a positive dual value means no primal point can exist.
fn primal_infeasible(ws: &mut Workspace, qp: &OcpQp) -> bool {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    let mut scale = 0.0f64;
    for kn in &ws.knots {
        scale = scale
            .max(amax(&kn.lam_l))
            .max(amax(&kn.lam_u))
            .max(amax(&kn.pi));
    }
    if !(scale > 1e3) {
        return false;
    }
    let inv = 1.0 / scale;
    let mut delta = 0.0;
    let mut r = 0.0f64;
    for k in 0..=n {
        let (head, tail) = ws.knots.split_at_mut(k);
        let kn = &mut tail[0];
        let nu = kn.nu;
        for i in 0..kn.v.len() {
            kn.tmp_v[i] = (kn.lam_u[i] - kn.lam_l[i]) * inv;
            if kn.has_u[i] > 0.0 {
                delta -= kn.lam_u[i] * inv * kn.ub[i];
            }
            if kn.has_l[i] > 0.0 {
                delta += kn.lam_l[i] * inv * kn.lb[i];
            }
        }
        if k < n {
            delta += kn.pi.dot(&qp.c[k]) * inv;
        }
        if k == 0 {
            // constants from the fixed x_0
            if n > 0 {
                kn.tmp_x.gemv(1.0, &qp.a[0], &qp.x0, 0.0);
                delta += kn.pi.dot(&kn.tmp_x) * inv;
            }
            if kn.ng > 0 {
                kn.tmp_g.gemv(1.0, &qp.c_mat[0], &qp.x0, 0.0);
                delta += kn.tmp_g.dot(&kn.tmp_v.rows(nx + nu, kn.ng));
            }
        } else {
            kn.tmp_x2.copy_from(&kn.tmp_v.rows(0, nx));
            if kn.ng > 0 {
                kn.tmp_x2
                    .gemv_tr(1.0, &qp.c_mat[k], &kn.tmp_v.rows(nx + nu, kn.ng), 1.0);
            }
            if k < n {
                kn.tmp_x2.gemv_tr(inv, &qp.a[k], &kn.pi, 1.0);
            }
            kn.tmp_x2.axpy(-inv, &head[k - 1].pi, 1.0);
            r = r.max(amax(&kn.tmp_x2));
        }
        if k < n {
            kn.tmp_u.copy_from(&kn.tmp_v.rows(nx, nu));
            if kn.ng > 0 {
                kn.tmp_u
                    .gemv_tr(1.0, &qp.d_mat[k], &kn.tmp_v.rows(nx + nu, kn.ng), 1.0);
            }
            kn.tmp_u.gemv_tr(inv, &qp.b[k], &kn.pi, 1.0);
            r = r.max(amax(&kn.tmp_u));
        }
    }
    delta > 1e-6 && r <= 1e-6 * delta.max(1e-3)
}

fn write_solution(ws: &Workspace, sol: &mut OcpQpSolution) {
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
