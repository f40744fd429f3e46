//! `ClarabelBackend`: solves an `OcpQp` with the Clarabel interior point by mapping it to Clarabel's
//! standard form once per sparsity pattern and updating the values in place on every later solve.
//!
//! Standard form: minimise 1/2 w^T P w + q^T w subject to A w + s = b, s in K, with the variables
//! w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N] and the rows
//! `[x_0 = x0 ; x_{k+1} - A_k x_k - B_k u_k = c_k (k < N)]` in the zero cone, then, per knot, one row in
//! the nonnegative cone for every *finite* side of a bound (x_ub, x_lb, u_ub, u_lb, g_ub, g_lb). A
//! soft side (a general row with `g_penalty` > 0) gets a slack variable s >= 0, appended after the
//! OCP's variables, in its row (g_lb - s <= g, g <= g_ub + s), at the cost `g_penalty` s.
//! Every block is stored dense (structural zeros kept, `input_sparse_dropzeros(false)`), so values can
//! change freely between ticks. Which bound sides are finite decides the row pattern: it is recorded at
//! the first solve and the solver is rebuilt only when it changes (in RTI the limits are the same each
//! tick, so that never happens after the first tick). Clipping infinite bounds to a large finite value
//! instead would keep the pattern but puts rows with huge slacks into the interior point.
//!
//! Clarabel returns `Solved` at a stationary point that is a *maximiser* when P is indefinite: this
//! backend does not check convexity (that would cost an eigen-decomposition per block each tick); the
//! OCP side guarantees PSD Hessian blocks (Gauss-Newton plus validated, non-negative weights).
use super::{
    Block, OcpDims, OcpQp, OcpQpSolution, QpBackend, QpDataError, QpSettingsError, QpSparsity,
    QpStatus,
};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// Settings of the Clarabel backend, with the default of each field (why: docs/tuning.md).
#[derive(Clone, Debug, PartialEq)]
pub struct ClarabelSettings {
    /// maximum interior-point iterations (default 100)
    pub max_iter: u32,
    /// wall-clock limit per solve in seconds, `f64::INFINITY` for none (default infinity)
    pub time_limit_s: f64,
    /// absolute and relative duality-gap tolerance (default 1e-8)
    pub tol_gap: f64,
    /// primal/dual feasibility tolerance (default 1e-8)
    pub tol_feas: f64,
    /// KKT iterative refinement (default false)
    pub iterative_refinement: bool,
    /// Ruiz equilibration, computed once when the solver is built (default true)
    pub equilibrate: bool,
}

impl Default for ClarabelSettings {
    fn default() -> Self {
        ClarabelSettings {
            max_iter: 100,
            time_limit_s: f64::INFINITY,
            tol_gap: 1e-8,
            tol_feas: 1e-8,
            iterative_refinement: false,
            equilibrate: true,
        }
    }
}

impl ClarabelSettings {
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
        for (name, v) in [("tol_gap", self.tol_gap), ("tol_feas", self.tol_feas)] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return bad(name, v, "must be in (0, 1)");
            }
        }
        Ok(())
    }

    /// Clarabel's settings: these, verbose and presolve off (updates in place need it), structural
    /// zeros kept. Panics unless `validate` passed.
    pub(crate) fn to_clarabel(&self) -> DefaultSettings<f64> {
        DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .iterative_refinement_enable(self.iterative_refinement)
            .equilibrate_enable(self.equilibrate)
            .max_iter(self.max_iter)
            .time_limit(self.time_limit_s)
            .tol_gap_abs(self.tol_gap)
            .tol_gap_rel(self.tol_gap)
            .tol_feas(self.tol_feas)
            .build()
            .expect("validated clarabel settings")
    }
}

/// Where one nonzero of P comes from (P is upper triangular; Hessian blocks are symmetrised).
#[derive(Clone, Copy, Debug)]
enum PSrc {
    Q {
        k: usize,
        i: usize,
        j: usize,
    },
    /// S_k[row, col]: row indexes u, col indexes x
    S {
        k: usize,
        row: usize,
        col: usize,
    },
    R {
        k: usize,
        i: usize,
        j: usize,
    },
}

/// Where one nonzero of A comes from.
#[derive(Clone, Copy, Debug)]
enum ASrc {
    Const(f64),
    NegA {
        k: usize,
        i: usize,
        j: usize,
    },
    NegB {
        k: usize,
        i: usize,
        j: usize,
    },
    C {
        k: usize,
        i: usize,
        j: usize,
        sign: f64,
    },
    D {
        k: usize,
        i: usize,
        j: usize,
        sign: f64,
    },
}

/// Which bound a nonnegative-cone row represents.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    XUb,
    XLb,
    UUb,
    ULb,
    GUb,
    GLb,
}

/// Where one entry of b comes from.
#[derive(Clone, Copy, Debug)]
enum BSrc {
    /// s >= 0 of a soft side's slack
    Zero,
    X0(usize),
    Dyn {
        k: usize,
        i: usize,
    },
    Bound {
        side: Side,
        k: usize,
        i: usize,
    },
}

/// The standard-form problem for one pattern, with the recipe to refill its values.
struct StandardForm {
    dims: OcpDims,
    /// the structural zeros the pattern leaves out
    sparsity: QpSparsity,
    /// finite-ness of every bound side, in row order (the pattern key)
    finite: Vec<bool>,
    /// soft-ness of every finite side of a general row, in row order (the pattern key too)
    soft: Vec<bool>,
    /// the row (knot, index) whose penalty each slack variable carries, in variable order
    slack_src: Vec<(usize, usize)>,
    p: CscMatrix<f64>,
    p_src: Vec<PSrc>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    a_src: Vec<ASrc>,
    b: Vec<f64>,
    b_src: Vec<BSrc>,
    cones: Vec<SupportedConeT<f64>>,
    n_eq: usize,
}

fn x_off(d: &OcpDims, k: usize) -> usize {
    k * (d.nx + d.nu)
}
fn u_off(d: &OcpDims, k: usize) -> usize {
    k * (d.nx + d.nu) + d.nx
}
fn n_var(d: &OcpDims) -> usize {
    d.n * (d.nx + d.nu) + d.nx
}

/// Visit every bound side in row order: (side, knot, index, value of the bound).
fn for_each_side(qp: &OcpQp, mut f: impl FnMut(Side, usize, usize, f64)) {
    let d = &qp.dims;
    for k in 0..=d.n {
        if k >= 1 {
            for i in 0..d.nx {
                f(Side::XUb, k, i, qp.x_ub[k][i]);
                f(Side::XLb, k, i, qp.x_lb[k][i]);
            }
        }
        if k < d.n {
            for i in 0..d.nu {
                f(Side::UUb, k, i, qp.u_ub[k][i]);
                f(Side::ULb, k, i, qp.u_lb[k][i]);
            }
        }
        for i in 0..d.ng[k] {
            f(Side::GUb, k, i, qp.g_ub[k][i]);
            f(Side::GLb, k, i, qp.g_lb[k][i]);
        }
    }
}

/// The number of soft sides: finite sides of general rows with a penalty.
fn soft_sides(qp: &OcpQp) -> usize {
    let mut ns = 0;
    for_each_side(qp, |side, k, i, v| {
        if v.is_finite() && matches!(side, Side::GUb | Side::GLb) && qp.g_penalty[k][i] > 0.0 {
            ns += 1;
        }
    });
    ns
}

/// Build a CSC matrix from (row, col, source) triplets, returning the matrix (zeros) and the sources in
/// nonzero order.
pub(crate) fn csc_from<T: Copy>(
    m: usize,
    n: usize,
    mut t: Vec<(usize, usize, T)>,
) -> (CscMatrix<f64>, Vec<T>) {
    t.sort_by_key(|&(r, c, _)| (c, r));
    let mut colptr = vec![0usize; n + 1];
    for &(_, c, _) in &t {
        colptr[c + 1] += 1;
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    let rowval = t.iter().map(|e| e.0).collect();
    let src = t.iter().map(|e| e.2).collect();
    let nnz = t.len();
    (CscMatrix::new(m, n, colptr, rowval, vec![0.0; nnz]), src)
}

impl StandardForm {
    fn build(qp: &OcpQp) -> StandardForm {
        let d = qp.dims.clone();
        let (n, nx, nu) = (d.n, d.nx, d.nu);
        let nv = n_var(&d);

        // P: upper triangle of each knot's dense [Q S^T; S R] block
        let mut pt = Vec::new();
        for k in 0..=n {
            let xo = x_off(&d, k);
            for j in 0..nx {
                for i in 0..=j {
                    pt.push((xo + i, xo + j, PSrc::Q { k, i, j }));
                }
            }
            if k < n {
                let uo = u_off(&d, k);
                let sp = &qp.sparsity;
                for j in 0..nu {
                    for i in 0..nx {
                        if sp.may_be_nonzero(Block::S, j, i) {
                            pt.push((xo + i, uo + j, PSrc::S { k, row: j, col: i }));
                        }
                    }
                    for i in 0..=j {
                        if sp.may_be_nonzero(Block::R, i, j) {
                            pt.push((uo + i, uo + j, PSrc::R { k, i, j }));
                        }
                    }
                }
            }
        }
        // the slacks of soft sides (if any) come after the OCP's variables, with no quadratic cost
        let ns = soft_sides(qp);
        let (p, p_src) = csc_from(nv + ns, nv + ns, pt);

        // A and b
        let mut at = Vec::new();
        let mut b_src = Vec::new();
        let mut row = 0;
        for i in 0..nx {
            at.push((row, i, ASrc::Const(1.0)));
            b_src.push(BSrc::X0(i));
            row += 1;
        }
        for k in 0..n {
            for i in 0..nx {
                at.push((row, x_off(&d, k + 1) + i, ASrc::Const(1.0)));
                for j in 0..nx {
                    if qp.sparsity.may_be_nonzero(Block::A, i, j) {
                        at.push((row, x_off(&d, k) + j, ASrc::NegA { k, i, j }));
                    }
                }
                for j in 0..nu {
                    if qp.sparsity.may_be_nonzero(Block::B, i, j) {
                        at.push((row, u_off(&d, k) + j, ASrc::NegB { k, i, j }));
                    }
                }
                b_src.push(BSrc::Dyn { k, i });
                row += 1;
            }
        }
        let n_eq = row;
        let mut finite = Vec::new();
        let mut soft = Vec::new();
        let mut slack_src = Vec::new();
        for_each_side(qp, |side, k, i, v| {
            let fin = v.is_finite();
            finite.push(fin);
            if !fin {
                return;
            }
            if matches!(side, Side::GUb | Side::GLb) {
                let is_soft = qp.g_penalty[k][i] > 0.0;
                soft.push(is_soft);
                if is_soft {
                    at.push((row, nv + slack_src.len(), ASrc::Const(-1.0)));
                    slack_src.push((k, i));
                }
            }
            let sign = match side {
                Side::XUb | Side::UUb | Side::GUb => 1.0,
                _ => -1.0,
            };
            match side {
                Side::XUb | Side::XLb => at.push((row, x_off(&d, k) + i, ASrc::Const(sign))),
                Side::UUb | Side::ULb => at.push((row, u_off(&d, k) + i, ASrc::Const(sign))),
                Side::GUb | Side::GLb => {
                    for j in 0..nx {
                        at.push((row, x_off(&d, k) + j, ASrc::C { k, i, j, sign }));
                    }
                    if k < n {
                        for j in 0..nu {
                            if qp.sparsity.may_be_nonzero(Block::D, i, j) {
                                at.push((row, u_off(&d, k) + j, ASrc::D { k, i, j, sign }));
                            }
                        }
                    }
                }
            }
            b_src.push(BSrc::Bound { side, k, i });
            row += 1;
        });
        // the slacks' own rows, s >= 0
        let ns = slack_src.len();
        for j in 0..ns {
            at.push((row, nv + j, ASrc::Const(-1.0)));
            b_src.push(BSrc::Zero);
            row += 1;
        }
        let m = row;
        let (a, a_src) = csc_from(m, nv + ns, at);
        let mut cones = vec![SupportedConeT::ZeroConeT(n_eq)];
        if m > n_eq {
            cones.push(SupportedConeT::NonnegativeConeT(m - n_eq));
        }
        let mut sf = StandardForm {
            sparsity: qp.sparsity.clone(),
            dims: d,
            finite,
            soft,
            slack_src,
            p,
            p_src,
            q: vec![0.0; nv + ns],
            a,
            a_src,
            b: vec![0.0; m],
            b_src,
            cones,
            n_eq,
        };
        sf.fill(qp);
        sf
    }

    /// Whether `qp` has this form's dimensions and finite-bound pattern (allocation free).
    fn matches(&self, qp: &OcpQp) -> bool {
        if qp.dims != self.dims || qp.sparsity != self.sparsity {
            return false;
        }
        let (mut idx, mut soft_idx) = (0, 0);
        let mut same = true;
        for_each_side(qp, |side, k, i, v| {
            let fin = v.is_finite();
            same &= self.finite[idx] == fin;
            idx += 1;
            if fin && matches!(side, Side::GUb | Side::GLb) {
                same &= self.soft.get(soft_idx) == Some(&(qp.g_penalty[k][i] > 0.0));
                soft_idx += 1;
            }
        });
        same && soft_idx == self.soft.len()
    }

    /// Overwrite every value from `qp` (same pattern), allocation free.
    fn fill(&mut self, qp: &OcpQp) {
        for (v, s) in self.p.nzval.iter_mut().zip(&self.p_src) {
            *v = match *s {
                PSrc::Q { k, i, j } => 0.5 * (qp.q_mat[k][(i, j)] + qp.q_mat[k][(j, i)]),
                PSrc::S { k, row, col } => qp.s_mat[k][(row, col)],
                PSrc::R { k, i, j } => 0.5 * (qp.r_mat[k][(i, j)] + qp.r_mat[k][(j, i)]),
            };
        }
        let d = &self.dims;
        for k in 0..=d.n {
            let xo = x_off(d, k);
            self.q[xo..xo + d.nx].copy_from_slice(qp.q_vec[k].as_slice());
            if k < d.n {
                let uo = u_off(d, k);
                self.q[uo..uo + d.nu].copy_from_slice(qp.r_vec[k].as_slice());
            }
        }
        let nv = n_var(d);
        for (j, &(k, i)) in self.slack_src.iter().enumerate() {
            self.q[nv + j] = qp.g_penalty[k][i];
        }
        for (v, s) in self.a.nzval.iter_mut().zip(&self.a_src) {
            *v = match *s {
                ASrc::Const(c) => c,
                ASrc::NegA { k, i, j } => -qp.a[k][(i, j)],
                ASrc::NegB { k, i, j } => -qp.b[k][(i, j)],
                ASrc::C { k, i, j, sign } => sign * qp.c_mat[k][(i, j)],
                ASrc::D { k, i, j, sign } => sign * qp.d_mat[k][(i, j)],
            };
        }
        for (v, s) in self.b.iter_mut().zip(&self.b_src) {
            *v = match *s {
                BSrc::Zero => 0.0,
                BSrc::X0(i) => qp.x0[i],
                BSrc::Dyn { k, i } => qp.c[k][i],
                BSrc::Bound { side, k, i } => match side {
                    Side::XUb => qp.x_ub[k][i],
                    Side::XLb => -qp.x_lb[k][i],
                    Side::UUb => qp.u_ub[k][i],
                    Side::ULb => -qp.u_lb[k][i],
                    Side::GUb => qp.g_ub[k][i],
                    Side::GLb => -qp.g_lb[k][i],
                },
            };
        }
    }

    /// Copy Clarabel's primal and dual solution back into the OCP layout.
    fn extract(&self, x: &[f64], z: &[f64], sol: &mut OcpQpSolution) {
        let d = &self.dims;
        for k in 0..=d.n {
            let xo = x_off(d, k);
            sol.x[k].as_mut_slice().copy_from_slice(&x[xo..xo + d.nx]);
            if k < d.n {
                let uo = u_off(d, k);
                sol.u[k].as_mut_slice().copy_from_slice(&x[uo..uo + d.nu]);
                for i in 0..d.nx {
                    sol.pi[k][i] = -z[d.nx + k * d.nx + i];
                }
            }
            sol.lam_x[k].fill(0.0);
            sol.lam_g[k].fill(0.0);
        }
        for l in sol.lam_u.iter_mut() {
            l.fill(0.0);
        }
        for (r, s) in self.b_src.iter().enumerate().skip(self.n_eq) {
            if let BSrc::Bound { side, k, i } = *s {
                let zr = z[r];
                match side {
                    Side::XUb => sol.lam_x[k][i] += zr,
                    Side::XLb => sol.lam_x[k][i] -= zr,
                    Side::UUb => sol.lam_u[k][i] += zr,
                    Side::ULb => sol.lam_u[k][i] -= zr,
                    Side::GUb => sol.lam_g[k][i] += zr,
                    Side::GLb => sol.lam_g[k][i] -= zr,
                }
            }
        }
    }
}

/// Borrowed view of the standard form: P (upper triangle), q, A, b.
pub struct StandardFormView<'a> {
    pub p: &'a CscMatrix<f64>,
    pub q: &'a [f64],
    pub a: &'a CscMatrix<f64>,
    pub b: &'a [f64],
}

/// Copy new values into a built solver whose pattern (P's and A's nonzeros, the cones) is unchanged:
/// the nonzeros of P (upper triangle) and A in CSC order, q and b. False when Clarabel refuses them.
// Vec, not slices: Clarabel's update methods take a sized `&Data`
#[allow(clippy::ptr_arg)]
pub(crate) fn update_in_place(
    solver: &mut DefaultSolver<f64>,
    p_nzval: &Vec<f64>,
    q: &Vec<f64>,
    a_nzval: &Vec<f64>,
    b: &Vec<f64>,
) -> bool {
    solver.update_P(p_nzval).is_ok()
        && solver.update_q(q).is_ok()
        && solver.update_A(a_nzval).is_ok()
        && solver.update_b(b).is_ok()
}

/// Map Clarabel's termination status to ours.
pub fn map_status(s: SolverStatus) -> QpStatus {
    match s {
        SolverStatus::Solved => QpStatus::Solved,
        SolverStatus::AlmostSolved => QpStatus::ReducedAccuracy,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            QpStatus::PrimalInfeasible
        }
        SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
            QpStatus::DualInfeasible
        }
        SolverStatus::MaxIterations => QpStatus::MaxIterations,
        SolverStatus::MaxTime => QpStatus::MaxTime,
        SolverStatus::NumericalError
        | SolverStatus::InsufficientProgress
        | SolverStatus::Unsolved
        | SolverStatus::CallbackTerminated => QpStatus::NumericalError,
    }
}

/// Clarabel behind `QpBackend`. The solver is built at the first solve for a pattern and updated in
/// place afterwards.
pub struct ClarabelBackend {
    settings: ClarabelSettings,
    form: Option<StandardForm>,
    solver: Option<DefaultSolver<f64>>,
    rebuilds: usize,
    last_error: Option<QpDataError>,
}

impl ClarabelBackend {
    pub fn new(settings: ClarabelSettings) -> Result<Self, QpSettingsError> {
        settings.validate()?;
        Ok(ClarabelBackend {
            settings,
            form: None,
            solver: None,
            rebuilds: 0,
            last_error: None,
        })
    }

    pub fn settings(&self) -> &ClarabelSettings {
        &self.settings
    }

    /// How many times the standard form was (re)built: 1 after the first solve, more only if the
    /// dimensions or the set of finite bounds changed.
    pub fn rebuilds(&self) -> usize {
        self.rebuilds
    }

    /// The reason of the last `NumericalError` caused by bad data, if any.
    pub fn last_data_error(&self) -> Option<&QpDataError> {
        self.last_error.as_ref()
    }

    /// The current standard form, unscaled, as last filled.
    pub fn standard_form(&self) -> Option<StandardFormView<'_>> {
        self.form.as_ref().map(|f| StandardFormView {
            p: &f.p,
            q: &f.q,
            a: &f.a,
            b: &f.b,
        })
    }

    /// Solve, reporting malformed shapes as an error (misuse) instead of a status.
    pub fn try_solve(
        &mut self,
        qp: &OcpQp,
        sol: &mut OcpQpSolution,
    ) -> Result<QpStatus, QpDataError> {
        sol.iterations = 0;
        if let Err(e) = qp.validate() {
            if e.is_non_finite() {
                self.last_error = Some(e);
                return Ok(QpStatus::NumericalError);
            }
            return Err(e);
        }
        if let Some((block, k, i, j)) = qp.structural_violation() {
            // a structural zero with a value: leaving it out would solve a different QP
            self.last_error = Some(QpDataError::StructuralNonzero {
                block,
                knot: k,
                row: i,
                col: j,
            });
            return Ok(QpStatus::NumericalError);
        }
        self.last_error = None;
        sol.ensure_dims(&qp.dims);
        if qp.has_crossed_bounds() {
            return Ok(QpStatus::PrimalInfeasible);
        }
        let reuse = matches!((&self.form, &self.solver), (Some(f), Some(_)) if f.matches(qp));
        if reuse {
            let form = self.form.as_mut().expect("checked");
            form.fill(qp);
            let solver = self.solver.as_mut().expect("checked");
            if !update_in_place(solver, &form.p.nzval, &form.q, &form.a.nzval, &form.b) {
                return Ok(QpStatus::NumericalError);
            }
        } else {
            let form = StandardForm::build(qp);
            self.solver = None;
            match DefaultSolver::new(
                &form.p,
                &form.q,
                &form.a,
                &form.b,
                &form.cones,
                self.settings.to_clarabel(),
            ) {
                Ok(s) => self.solver = Some(s),
                Err(_) => {
                    self.form = None;
                    return Ok(QpStatus::NumericalError);
                }
            }
            self.form = Some(form);
            self.rebuilds += 1;
        }
        let solver = self.solver.as_mut().expect("built above");
        solver.solve();
        let status = map_status(solver.solution.status);
        sol.iterations = solver.solution.iterations as usize;
        if status.is_usable() {
            let form = self.form.as_ref().expect("built above");
            form.extract(&solver.solution.x, &solver.solution.z, sol);
        }
        Ok(status)
    }
}

impl QpBackend for ClarabelBackend {
    fn name(&self) -> &'static str {
        "clarabel"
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
