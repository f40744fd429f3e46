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
//! Warm start (`warm_start`): the multipliers in the solution buffer (and the primal values too with
//! `warm_start_primal`), with slacks and multipliers pushed off the boundary. A warm solve that is not
//! `Solved` within `warm_start_max_iter` iterations is repeated cold, and the next
//! `warm_start_cooldown` solves start cold: interior points warm-start poorly while the active set
//! changes (measured on the reference closed loop: 4 iterations in steady state, against 7-11 cold).
use super::dense::{
    self, add, axpy, chol_partial_floor, dot, gemv, gemv_t, mtv_add, mv_add, symmetric_from_lower,
};
use super::{OcpDims, OcpQp, OcpQpSolution, QpBackend, QpDataError, QpSettingsError, QpStatus};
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
    /// accept the iterate as `ReducedAccuracy` at the iteration limit or a stall if the residuals and
    /// every complementarity pair lam * t are within this (default 1e-5)
    pub reduced_tol: f64,
    /// floor on the Cholesky pivots of the control blocks (default 1e-10)
    pub reg_floor: f64,
    /// fraction of the step to the boundary (default 0.995)
    pub fraction_to_boundary: f64,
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
    /// iterations allowed to a warm-started solve before it is abandoned for a cold start (default 8;
    /// a warm start that helps needs 3-6 on the RTI QPs, one that does not helps never)
    pub warm_start_max_iter: usize,
    /// after an abandoned warm start, this many solves start cold before warm starts are tried again
    /// (default 4): when the active set is changing, warm starts keep failing for a while
    pub warm_start_cooldown: usize,
    /// a warm-started solve is abandoned (and repeated cold) as soon as one of its steps is shorter
    /// than this fraction of the Newton step (default 0.3): a warm start that helps takes steps near
    /// 1 from the first iteration; one that does not crawls at 0-0.3 (measured on the reference
    /// closed loop), and waiting out `warm_start_max_iter` iterations for it is wasted time
    pub warm_start_min_step: f64,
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
            warm_start_primal: false,
            warm_start_max_iter: 8,
            warm_start_cooldown: 4,
            warm_start_min_step: 0.3,
            refine_steps: 1,
            warm_start_floor: 1e-2,
            warm_start_mu: 1e-4,
        }
    }
}

impl RiccatiSettings {
    /// The tolerance an RTI controller needs, with an early exit there: residuals 1e-8 (relative, as
    /// Clarabel's default), mean complementarity 1e-9, no iterative refinement, warm starts abandoned
    /// after 5 iterations (or at the first step shorter than `warm_start_min_step`) and then not tried
    /// for 10 solves. One RTI step is a Gauss-Newton step of the NLP, so solving its QP to 1e-9 buys
    /// nothing; measured on the reference closed loop this takes the steady-state solve from 8 to 3
    /// iterations (`wbmpc bench --qp riccati` vs `--qp riccati-full`). On its 199 RTI QPs: 829
    /// iterations in all and the two largest solves 14 and 13 iterations, against 835 and 17, 15
    /// without the step test (a failed warm start used to cost its full 5 iterations before the cold
    /// retry) and 931 with a cooldown of 4. `Default` is the full accuracy used for the cross-check
    /// against Clarabel.
    pub fn rti() -> Self {
        RiccatiSettings {
            tol: 1e-8,
            tol_comp: 1e-9,
            refine_steps: 0,
            warm_start_max_iter: 5,
            warm_start_cooldown: 10,
            ..Default::default()
        }
    }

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
        if !(self.warm_start_min_step >= 0.0 && self.warm_start_min_step < 1.0) {
            return bad(
                "warm_start_min_step",
                self.warm_start_min_step,
                "must be in [0, 1)",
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
    /// 1 / t_l and 1 / t_u, formed once per iteration by `factorise` (the Newton solves multiply by them)
    inv_t_l: DVector<f64>,
    inv_t_u: DVector<f64>,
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
    /// [Huu Hux; Hxu Hxx] of the Q-function (lower triangle, u first) after the partial Cholesky: the
    /// u columns hold chol(Huu) and L_xu, the bottom-right block the Schur complement P_k (k < N)
    fac: DMatrix<f64>,
    /// 1 / the diagonal of chol(Huu) in `fac`
    fac_inv_diag: DVector<f64>,
    /// P_{k+1} [B A] (nx x nz) of the backward recursion
    wbuf: DMatrix<f64>,
    /// the non-zeros of [B A] by column, found once per solve (k < N)
    ba: SparseCols,
    /// S_k = 0 and R_k diagonal, found once per solve
    s_zero: bool,
    r_diagonal: bool,
    /// the cost-to-go Hessian P_k (full, symmetric), from the trailing block of `fac` (1 <= k < N) or
    /// Qbar_N (k = N)
    p_mat: DMatrix<f64>,
    p_vec: DVector<f64>,
    /// Luu^-1 hu of the backward pass
    y_ff: DVector<f64>,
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
            inv_t_l: DVector::from_element(nv, 1.0),
            inv_t_u: DVector::from_element(nv, 1.0),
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
            fac: m(nu + nx, nu + nx),
            fac_inv_diag: z(nu),
            wbuf: m(nx, nu + nx),
            ba: SparseCols::with_capacity(nu + nx, nx * (nu + nx)),
            s_zero: false,
            r_diagonal: false,
            p_mat: m(nx, nx),
            p_vec: z(nx),
            y_ff: z(nu),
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
        }
    }
}

/// A matrix stored by columns, non-zeros only. The dynamics [B A] of a mobile manipulator are mostly
/// zeros (A = I plus the heading column, B = the wheel columns plus dt I for the arm): using only the
/// non-zeros makes the Riccati step O(nz^2) per knot instead of O(nz nx^2).
struct SparseCols {
    ptr: Vec<usize>,
    row: Vec<usize>,
    val: Vec<f64>,
}

impl SparseCols {
    fn with_capacity(ncols: usize, nnz: usize) -> Self {
        SparseCols {
            ptr: Vec::with_capacity(ncols + 1),
            row: Vec::with_capacity(nnz),
            val: Vec::with_capacity(nnz),
        }
    }

    /// Load the non-zeros of [B A] (no allocation: the capacity is the dense size).
    fn load(&mut self, b: &DMatrix<f64>, a: &DMatrix<f64>) {
        self.ptr.clear();
        self.row.clear();
        self.val.clear();
        self.ptr.push(0);
        for m in [b, a] {
            for j in 0..m.ncols() {
                for (r, &v) in m.column(j).iter().enumerate() {
                    if v != 0.0 {
                        self.row.push(r);
                        self.val.push(v);
                    }
                }
                self.ptr.push(self.row.len());
            }
        }
    }

    /// Column j as (rows, values).
    #[inline]
    fn col(&self, j: usize) -> (&[usize], &[f64]) {
        let (s, e) = (self.ptr[j], self.ptr[j + 1]);
        (&self.row[s..e], &self.val[s..e])
    }

    /// out += [B A] [u; x]
    fn mul_add(&self, u: &[f64], x: &[f64], out: &mut [f64]) {
        let nu = u.len();
        for (j, &wj) in u.iter().enumerate() {
            self.col_axpy(j, wj, out);
        }
        for (j, &wj) in x.iter().enumerate() {
            self.col_axpy(nu + j, wj, out);
        }
    }

    /// out += w [B A][:, j]
    #[inline]
    fn col_axpy(&self, j: usize, w: f64, out: &mut [f64]) {
        if w != 0.0 {
            let (rows, vals) = self.col(j);
            for (&r, &v) in rows.iter().zip(vals) {
                out[r] += v * w;
            }
        }
    }

    /// [B A][:, j]^T v
    #[inline]
    fn col_dot(&self, j: usize, v: &[f64]) -> f64 {
        let (rows, vals) = self.col(j);
        let mut s = 0.0;
        for (&r, &val) in rows.iter().zip(vals) {
            s += val * v[r];
        }
        s
    }

    /// out_u += B^T v, out_x += A^T v
    fn tr_mul_add(&self, v: &[f64], out_u: &mut [f64], out_x: &mut [f64]) {
        let nu = out_u.len();
        for (j, o) in out_u.iter_mut().enumerate() {
            *o += self.col_dot(j, v);
        }
        for (j, o) in out_x.iter_mut().enumerate() {
            *o += self.col_dot(nu + j, v);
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

/// dst = src (same length)
#[inline]
fn copy(dst: &mut DVector<f64>, src: &DVector<f64>) {
    dst.as_mut_slice().copy_from_slice(src.as_slice());
}

fn amax(v: &DVector<f64>) -> f64 {
    dense::amax(v.as_slice())
}

/// Largest step in (0, alpha] keeping z + a dz >= 0 (steps of sides that do not exist are zero).
/// The ratio is divided out only where the current step would cross zero, which is rare.
fn max_step(z: &DVector<f64>, dz: &DVector<f64>, alpha: f64) -> f64 {
    let mut a = alpha;
    for (&zi, &di) in z.as_slice().iter().zip(dz.as_slice()) {
        if zi + a * di < 0.0 {
            a = -zi / di;
        }
    }
    a
}

/// The Riccati interior point behind `QpBackend`.
pub struct RiccatiBackend {
    settings: RiccatiSettings,
    ws: Option<Workspace>,
    info: RiccatiInfo,
    last_error: Option<QpDataError>,
    /// solves left to start cold after an abandoned warm start
    cooldown: usize,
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
        // a buffer of zeros (a first solve) holds no warm start
        let mut warm =
            self.settings.warm_start && warm_ok && solution_is_finite(sol) && has_duals(sol);
        if warm && self.cooldown > 0 {
            self.cooldown -= 1;
            warm = false;
        }
        let mut status = self.run(qp, sol, if warm { Start::Warm } else { Start::Cold });
        self.info.warm_started = warm;
        if warm {
            self.info.warm_iterations = self.info.iterations;
        }
        // a warm start that does not reach full accuracy within its budget is abandoned
        if warm && status != QpStatus::Solved && status != QpStatus::MaxTime {
            let its = self.info.iterations;
            status = self.run(qp, sol, Start::Cold);
            self.info.iterations += its;
            self.info.warm_started = false;
            self.info.cold_retry = true;
            self.cooldown = self.settings.warm_start_cooldown;
        }
        sol.iterations = self.info.iterations;
        Ok(status)
    }

    /// One interior-point solve from `start`; the solution buffer is written only when usable.
    fn run(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution, start: Start) -> QpStatus {
        let t0 = Instant::now();
        let s = self.settings.clone();
        let ws = self.ws.as_mut().expect("workspace built");
        load_bounds(ws, qp);
        match start {
            Start::Cold => cold_start(ws, qp),
            Start::Warm => warm_start(
                ws,
                qp,
                sol,
                s.warm_start_floor,
                s.warm_start_mu,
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
        let max_iter = match start {
            Start::Cold => s.max_iter,
            Start::Warm => s.max_iter.min(s.warm_start_max_iter),
        };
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
                let nv = kn.v.len();
                let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
                let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
                let (tl, tu) = (&kn.t_l.as_slice()[..nv], &kn.t_u.as_slice()[..nv]);
                let (rl, ru) = (
                    &mut kn.rc_l.as_mut_slice()[..nv],
                    &mut kn.rc_u.as_mut_slice()[..nv],
                );
                for i in 0..nv {
                    rl[i] = hl[i] * ll[i] * tl[i];
                    ru[i] = hu[i] * lu[i] * tu[i];
                }
            }
            solve_newton(ws, qp, 0);
            // a step that is not finite (barrier terms of ~1e20 at strongly active bounds can break the
            // recursion) is never taken: the last iterate is classified below
            if !step_is_finite(ws) {
                status = QpStatus::NumericalError;
                break;
            }
            let alpha_aff = step_length(ws, 1.0);
            let mu_aff = if ws.m > 0 {
                let mut sum = 0.0;
                for kn in ws.knots.iter() {
                    let nv = kn.v.len();
                    let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
                    let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
                    let (tl, tu) = (&kn.t_l.as_slice()[..nv], &kn.t_u.as_slice()[..nv]);
                    let (dll, dlu) = (&kn.dlam_l.as_slice()[..nv], &kn.dlam_u.as_slice()[..nv]);
                    let (dtl, dtu) = (&kn.dt_l.as_slice()[..nv], &kn.dt_u.as_slice()[..nv]);
                    for i in 0..nv {
                        sum += hl[i] * (tl[i] + alpha_aff * dtl[i]) * (ll[i] + alpha_aff * dll[i]);
                        sum += hu[i] * (tu[i] + alpha_aff * dtu[i]) * (lu[i] + alpha_aff * dlu[i]);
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
                let nv = kn.v.len();
                let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
                let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
                let (tl, tu) = (&kn.t_l.as_slice()[..nv], &kn.t_u.as_slice()[..nv]);
                let (dll, dlu) = (
                    &kn.aff_dlam_l.as_slice()[..nv],
                    &kn.aff_dlam_u.as_slice()[..nv],
                );
                let (dtl, dtu) = (&kn.aff_dt_l.as_slice()[..nv], &kn.aff_dt_u.as_slice()[..nv]);
                let (rl, ru) = (
                    &mut kn.rc_l.as_mut_slice()[..nv],
                    &mut kn.rc_u.as_mut_slice()[..nv],
                );
                let smu = sigma * mu;
                for i in 0..nv {
                    rl[i] = hl[i] * (ll[i] * tl[i] + dtl[i] * dll[i] - smu);
                    ru[i] = hu[i] * (lu[i] * tu[i] + dtu[i] * dlu[i] - smu);
                }
            }
            // refinement matters only once the barrier terms are large (mu small)
            let refine = if mu < 1e-4 { s.refine_steps } else { 0 };
            solve_newton(ws, qp, refine);
            let alpha =
                (s.fraction_to_boundary * step_length(ws, 1.0 / s.fraction_to_boundary)).min(1.0);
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

/// Whether the Newton step in the workspace is finite everywhere.
fn step_is_finite(ws: &Workspace) -> bool {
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
fn max_complementarity(ws: &Workspace) -> f64 {
    let mut m = 0.0f64;
    for kn in &ws.knots {
        for i in 0..kn.v.len() {
            m = m
                .max(kn.has_l[i] * kn.lam_l[i] * kn.t_l[i])
                .max(kn.has_u[i] * kn.lam_u[i] * kn.t_u[i]);
        }
    }
    m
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

/// Copy the bounds of `qp` into the value-vector layout and count the sides.
fn load_bounds(ws: &mut Workspace, qp: &OcpQp) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    let mut m = 0;
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        if k < n {
            kn.ba.load(&qp.b[k], &qp.a[k]);
            kn.s_zero = qp.s_mat[k].iter().all(|&v| v == 0.0);
            let r = &qp.r_mat[k];
            kn.r_diagonal = (0..kn.nu).all(|j| (0..kn.nu).all(|i| i == j || r[(i, j)] == 0.0));
        }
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

/// out = [x; u; C x + D u], the value-vector layout.
fn stack_value_vector(
    out: &mut DVector<f64>,
    x: &DVector<f64>,
    u: &DVector<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
) {
    let (nx, nu, ng) = (x.len(), u.len(), c.nrows());
    let o = out.as_mut_slice();
    o[..nx].copy_from_slice(x.as_slice());
    o[nx..nx + nu].copy_from_slice(u.as_slice());
    if ng > 0 {
        let g = &mut o[nx + nu..nx + nu + ng];
        g.fill(0.0);
        mv_add(c.as_slice(), ng, x.as_slice(), g);
        if nu > 0 {
            mv_add(d.as_slice(), ng, u.as_slice(), g);
        }
    }
}

/// Map a value-vector quantity y = [y_x; y_u; y_g] back to the variables: out_x += y_x + C^T y_g,
/// out_u += y_u + D^T y_g (out_u is empty at the last knot, which has no u).
fn map_to_xu(y: &[f64], c: &DMatrix<f64>, d: &DMatrix<f64>, out_x: &mut [f64], out_u: &mut [f64]) {
    let (nx, nu, ng) = (out_x.len(), out_u.len(), c.nrows());
    add(&y[..nx], out_x);
    add(&y[nx..nx + nu], out_u);
    if ng > 0 {
        let yg = &y[nx + nu..nx + nu + ng];
        mtv_add(1.0, c.as_slice(), yg, out_x);
        if nu > 0 {
            mtv_add(1.0, d.as_slice(), yg, out_u);
        }
    }
}

/// v = [x; u; C x + D u] at knot k.
fn eval_v(kn: &mut Knot, qp: &OcpQp, k: usize) {
    stack_value_vector(&mut kn.v, &kn.x, &kn.u, &qp.c_mat[k], &qp.d_mat[k]);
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
    rollout(ws, qp);
    for kn in ws.knots.iter_mut() {
        slacks_from_v(kn, 1.0);
        kn.lam_l.copy_from(&kn.has_l);
        kn.lam_u.copy_from(&kn.has_u);
        kn.pi.fill(0.0);
    }
}

/// Primal start: u = 0 moved inside its bounds, x rolled out through the dynamics from x0; fills v.
fn rollout(ws: &mut Workspace, qp: &OcpQp) {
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
fn warm_start(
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
        eval_v(kn, qp, k);
        {
            let nv = kn.v.len();
            let v = &kn.v.as_slice()[..nv];
            let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
            let (lb, ub) = (&kn.lb.as_slice()[..nv], &kn.ub.as_slice()[..nv]);
            let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
            let (tl, tu) = (&kn.t_l.as_slice()[..nv], &kn.t_u.as_slice()[..nv]);
            let (rl, ru) = (
                &mut kn.rp_l.as_mut_slice()[..nv],
                &mut kn.rp_u.as_mut_slice()[..nv],
            );
            for i in 0..nv {
                // sides that do not exist have infinite bounds: select, never multiply by 0
                rl[i] = if hl[i] > 0.0 {
                    -v[i] + tl[i] + lb[i]
                } else {
                    0.0
                };
                ru[i] = if hu[i] > 0.0 {
                    v[i] + tu[i] - ub[i]
                } else {
                    0.0
                };
                comp += hl[i] * ll[i] * tl[i] + hu[i] * lu[i] * tu[i];
            }
            r_ineq = r_ineq.max(dense::amax(rl)).max(dense::amax(ru));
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
        copy(&mut kn.tmp_x, &kn.grad_x);
        copy(&mut kn.tmp_u, &kn.grad_u);
        map_to_xu(
            kn.tmp_v.as_slice(),
            &qp.c_mat[k],
            &qp.d_mat[k],
            kn.tmp_x.as_mut_slice(),
            kn.tmp_u.as_mut_slice(),
        );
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
    (r_stat, r_eq, r_ineq, mu)
}

/// Condensed Hessians with the barrier terms, and the Riccati factorisation (see `Knot::fac`).
/// Returns the number of floored pivots.
fn factorise(ws: &mut Workspace, qp: &OcpQp, floor: f64) -> usize {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        let nu = kn.nu;
        // diag of the barrier in v-space, into tmp_v; the inverse slacks for the Newton solves
        {
            let nv = kn.v.len();
            let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
            let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
            let (tl, tu) = (&kn.t_l.as_slice()[..nv], &kn.t_u.as_slice()[..nv]);
            let (itl, itu) = (
                &mut kn.inv_t_l.as_mut_slice()[..nv],
                &mut kn.inv_t_u.as_mut_slice()[..nv],
            );
            let d = &mut kn.tmp_v.as_mut_slice()[..nv];
            for i in 0..nv {
                itl[i] = 1.0 / tl[i];
                itu[i] = 1.0 / tu[i];
                d[i] = hl[i] * ll[i] * itl[i] + hu[i] * lu[i] * itu[i];
            }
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
            // rank-one updates d_r c_r c_r^T (rows of C and D copied out, they are strided)
            let (cm, dm) = (&qp.c_mat[k], &qp.d_mat[k]);
            for r in 0..kn.ng {
                let d = kn.tmp_v[nx + nu + r];
                if d == 0.0 {
                    continue;
                }
                for j in 0..nx {
                    kn.tmp_x2[j] = cm[(r, j)];
                }
                let c = kn.tmp_x2.as_slice();
                let hq = kn.hbar_q.as_mut_slice();
                for j in 0..nx {
                    if c[j] != 0.0 {
                        axpy(d * c[j], c, &mut hq[j * nx..(j + 1) * nx]);
                    }
                }
                if nu > 0 {
                    let mut any = false;
                    for j in 0..nu {
                        kn.tmp_u[j] = dm[(r, j)];
                        any |= kn.tmp_u[j] != 0.0;
                    }
                    if any {
                        let du = kn.tmp_u.as_slice();
                        // S (nu x nx) += d D_r^T C_r, R += d D_r^T D_r
                        let hs = kn.hbar_s.as_mut_slice();
                        for j in 0..nx {
                            axpy(d * c[j], du, &mut hs[j * nu..(j + 1) * nu]);
                        }
                        let hr = kn.hbar_r.as_mut_slice();
                        for j in 0..nu {
                            axpy(d * du[j], du, &mut hr[j * nu..(j + 1) * nu]);
                        }
                    }
                }
            }
        }
    }
    // backward recursion: F = [Rbar Sbar; Sbar^T Qbar] + [B A]^T P_{k+1} [B A], with [B A] used by its
    // non-zeros; a partial Cholesky of the u columns of F leaves P_k (its Schur complement) in the
    // trailing block. P_N = Qbar_N.
    let mut floored = 0;
    {
        let kn = &mut ws.knots[n];
        kn.p_mat.copy_from(&kn.hbar_q);
    }
    for k in (0..n).rev() {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        let next = &tail[0];
        let nu = kn.nu;
        let nz = nu + nx;
        {
            // W = P [B A] (nx x nz), column j = sum over the non-zeros (r, v) of column j of v P[:, r]
            let p = next.p_mat.as_slice();
            let w = kn.wbuf.as_mut_slice();
            w.fill(0.0);
            for j in 0..nz {
                let out = &mut w[j * nx..(j + 1) * nx];
                let (rows, vals) = kn.ba.col(j);
                for (&r, &v) in rows.iter().zip(vals) {
                    axpy(v, &p[r * nx..(r + 1) * nx], out);
                }
            }
        }
        {
            let (hq, hs, hr) = (
                kn.hbar_q.as_slice(),
                kn.hbar_s.as_slice(),
                kn.hbar_r.as_slice(),
            );
            let w = kn.wbuf.as_slice();
            let f = kn.fac.as_mut_slice();
            for j in 0..nz {
                let col = &mut f[j * nz..(j + 1) * nz];
                if j < nu {
                    col[j..nu].copy_from_slice(&hr[j * nu + j..(j + 1) * nu]);
                    // rows of x: S^T[:, j] = S[j, :], a row of the column-major S (stride nu)
                    for (i, c) in col[nu..nz].iter_mut().enumerate() {
                        *c = hs[i * nu + j];
                    }
                } else {
                    let jx = j - nu;
                    col[j..nz].copy_from_slice(&hq[jx * nx + jx..(jx + 1) * nx]);
                }
            }
            // lower triangle += [B A]^T W: row i gets sum over the non-zeros (r, v) of column i of
            // [B A] of v W[r, j], j <= i (W column-major, stride nx; F column-major, stride nz)
            for i in 0..nz {
                let (rows, vals) = kn.ba.col(i);
                for (&r, &v) in rows.iter().zip(vals) {
                    let (wr, fi) = (&w[r..], &mut f[i..]);
                    for j in 0..=i {
                        fi[j * nz] += v * wr[j * nx];
                    }
                }
            }
        }
        // at k = 0 the x rows are not needed beyond L_xu (x_0 is fixed)
        floored += chol_partial_floor(
            kn.fac.as_mut_slice(),
            nz,
            nu,
            floor,
            k >= 1,
            kn.fac_inv_diag.as_mut_slice(),
        );
        if k >= 1 {
            symmetric_from_lower(kn.fac.as_slice(), nz, nu, kn.p_mat.as_mut_slice());
        }
    }
    floored
}

/// Newton step for the complementarity right-hand side in rc_l / rc_u, using the last factorisation,
/// with `refine` steps of iterative refinement on the LQ system. Fills dx, du, pi_new, dv, dt, dlam.
fn solve_newton(ws: &mut Workspace, qp: &OcpQp, refine: usize) {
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
    }
}

/// Solve the LQ subproblem min sum 1/2 w^T Hbar w + g^T w s.t. dx_{k+1} = A dx + B du + e_k, dx_0 = 0,
/// with the factorisation in the workspace; e_k = rdyn_k if `with_dynamics_residual`, else 0.
/// Writes dx, du and the multipliers pi_new (= P_{k+1} dx_{k+1} + p_{k+1}).
fn solve_lq(ws: &mut Workspace, with_dynamics_residual: bool) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    // backward: t = p_{k+1} + P_{k+1} e, hu = g_u + B^T t, hx = g_x + A^T t, y = Luu^-1 hu,
    // p_k = hx - Lxu y
    {
        let kn = &mut ws.knots[n];
        copy(&mut kn.p_vec, &kn.g_x);
    }
    for k in (0..n).rev() {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        let next = &tail[0];
        copy(&mut kn.tmp_x, &next.p_vec);
        if with_dynamics_residual {
            mv_add(
                next.p_mat.as_slice(),
                nx,
                kn.rdyn.as_slice(),
                kn.tmp_x.as_mut_slice(),
            );
        }
        let nu = kn.nu;
        let nz = nu + nx;
        copy(&mut kn.y_ff, &kn.g_u);
        copy(&mut kn.p_vec, &kn.g_x);
        kn.ba.tr_mul_add(
            kn.tmp_x.as_slice(),
            kn.y_ff.as_mut_slice(),
            kn.p_vec.as_mut_slice(),
        );
        let f = kn.fac.as_slice();
        let inv = kn.fac_inv_diag.as_slice();
        let y = kn.y_ff.as_mut_slice();
        for j in 0..nu {
            y[j] *= inv[j];
            let yj = y[j];
            axpy(-yj, &f[j * nz + j + 1..j * nz + nu], &mut y[j + 1..nu]);
        }
        if k >= 1 {
            // p -= L_xu y
            gemv(-1.0, &f[nu..], nz, nx, y, kn.p_vec.as_mut_slice());
        }
    }
    // forward: du = -Luu^-T (y + Lxu^T dx), dx_{k+1} = e + A dx + B du, pi = p_{k+1} + P_{k+1} dx_{k+1}
    ws.knots[0].dx.fill(0.0);
    for k in 0..n {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        let nu = kn.nu;
        let nz = nu + nx;
        {
            let f = kn.fac.as_slice();
            let inv = kn.fac_inv_diag.as_slice();
            let dx = kn.dx.as_slice();
            let y = kn.y_ff.as_slice();
            let z = kn.du.as_mut_slice();
            // z = y + L_xu^T dx
            z.copy_from_slice(y);
            gemv_t(1.0, &f[nu..], nz, dx, z);
            for j in (0..nu).rev() {
                let s = z[j] - dot(&f[j * nz + j + 1..j * nz + nu], &z[j + 1..nu]);
                z[j] = s * inv[j];
            }
            for v in z.iter_mut() {
                *v = -*v;
            }
        }
        let next = &mut tail[0];
        if with_dynamics_residual {
            copy(&mut next.dx, &kn.rdyn);
        } else {
            next.dx.fill(0.0);
        }
        kn.ba
            .mul_add(kn.du.as_slice(), kn.dx.as_slice(), next.dx.as_mut_slice());
        copy(&mut kn.pi_new, &next.p_vec);
        mv_add(
            next.p_mat.as_slice(),
            nx,
            next.dx.as_slice(),
            kn.pi_new.as_mut_slice(),
        );
    }
}

/// Largest step in (0, cap] keeping every slack and multiplier nonnegative.
fn step_length(ws: &Workspace, cap: f64) -> f64 {
    let mut a = cap;
    for kn in &ws.knots {
        a = max_step(&kn.t_l, &kn.dt_l, a);
        a = max_step(&kn.t_u, &kn.dt_u, a);
        a = max_step(&kn.lam_l, &kn.dlam_l, a);
        a = max_step(&kn.lam_u, &kn.dlam_u, a);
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
        // steps of sides that do not exist are zero, so every entry can be updated
        kn.t_l.axpy(alpha, &kn.dt_l, 1.0);
        kn.t_u.axpy(alpha, &kn.dt_u, 1.0);
        kn.lam_l.axpy(alpha, &kn.dlam_l, 1.0);
        kn.lam_u.axpy(alpha, &kn.dlam_u, 1.0);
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
    if scale.is_nan() || scale <= 1e3 {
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
