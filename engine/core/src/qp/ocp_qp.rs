//! The OCP-structured quadratic program that one RTI iteration solves: `OcpQp` (data, dimensions,
//! structural zeros, validation) and `OcpQpSolution`.
//!
//! Variables per knot k = 0..=N: x_k (nx), and u_k (nu) for k < N. The QP is
//!
//! ```text
//! minimise   sum_{k<N} 1/2 [x;u]^T [Q_k S_k^T; S_k R_k] [x;u] + q_k^T x + r_k^T u  +  1/2 x_N^T Q_N x_N + q_N^T x_N
//! subject to x_0 = x0
//!            x_{k+1} = A_k x_k + B_k u_k + c_k                      k < N
//!            x_lb_k <= x_k <= x_ub_k   (k >= 1),  u_lb_k <= u_k <= u_ub_k   (k < N)   (+-inf = no bound)
//!            g_lb_k <= C_k x_k + D_k u_k <= g_ub_k                   (ng_k rows per knot; D_N unused)
//! ```
//! A general row with `g_penalty_k[i] = rho > 0` is *soft*: its bounds may be violated by slacks
//! s_l, s_u >= 0 (g_lb - s_l <= g <= g_ub + s_u) at the cost rho (s_l + s_u) (an exact L1 penalty: a
//! QP whose hard rows are feasible with multipliers below rho has the same solution), so no soft row
//! can make the QP infeasible. The MPC's collision rows are hard, and soft only in the re-solve of a
//! QP that is primal infeasible with them (`RtiSolver::feedback`, `OcpSettings::collision_penalty`).
//! `OcpQp::objective` leaves the penalty out (the NLP cost has no such term either).
//! In RTI the variables are the steps (dx, du) around the linearisation point.
use nalgebra::{DMatrix, DVector};

/// Dimensions of an OCP QP: horizon N, state and control sizes, general constraint rows per knot.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OcpDims {
    pub n: usize,
    pub nx: usize,
    pub nu: usize,
    /// general inequality rows at each knot, length n + 1
    pub ng: Vec<usize>,
}

/// Problem data of one OCP QP, allocated once for its dimensions and overwritten in place each tick.
#[derive(Clone, Debug)]
pub struct OcpQp {
    pub dims: OcpDims,
    /// Hessian blocks, k = 0..=N (Q_N is the terminal block).
    pub q_mat: Vec<DMatrix<f64>>,
    /// cross terms S_k (nu x nx), k < N
    pub s_mat: Vec<DMatrix<f64>>,
    /// control Hessian R_k (nu x nu), k < N
    pub r_mat: Vec<DMatrix<f64>>,
    /// state gradient q_k, k = 0..=N
    pub q_vec: Vec<DVector<f64>>,
    /// control gradient r_k, k < N
    pub r_vec: Vec<DVector<f64>>,
    /// dynamics A_k (nx x nx), B_k (nx x nu), c_k (nx), k < N
    pub a: Vec<DMatrix<f64>>,
    pub b: Vec<DMatrix<f64>>,
    pub c: Vec<DVector<f64>>,
    /// the fixed initial state
    pub x0: DVector<f64>,
    /// state bounds, k = 0..=N (the k = 0 entries are ignored: x_0 is fixed)
    pub x_lb: Vec<DVector<f64>>,
    pub x_ub: Vec<DVector<f64>>,
    /// control bounds, k < N
    pub u_lb: Vec<DVector<f64>>,
    pub u_ub: Vec<DVector<f64>>,
    /// general constraints C_k (ng_k x nx), D_k (ng_k x nu; zero columns at k = N), bounds
    pub c_mat: Vec<DMatrix<f64>>,
    pub d_mat: Vec<DMatrix<f64>>,
    pub g_lb: Vec<DVector<f64>>,
    pub g_ub: Vec<DVector<f64>>,
    /// exact-penalty weight rho of each general row per unit of violation, k = 0..=N: 0 = hard (the
    /// default), > 0 = soft (see the module doc)
    pub g_penalty: Vec<DVector<f64>>,
    /// entries that are zero by the problem's structure (the same at every tick), so that sparse
    /// backends leave them out; default: none (dense blocks)
    pub sparsity: QpSparsity,
}

/// Structural zeros of an OCP QP, known from the model (not from this tick's values). A backend that
/// uses them must refuse data that breaks them (`OcpQp::structural_violation`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct QpSparsity {
    /// the entries of A_k that can be non-zero (every k); None: all
    pub a: Option<DMatrix<bool>>,
    /// the entries of B_k that can be non-zero (every k); None: all
    pub b: Option<DMatrix<bool>>,
    /// S_k = 0 for every k
    pub s_zero: bool,
    /// R_k diagonal for every k
    pub r_diagonal: bool,
    /// D_k = 0 for every k
    pub d_zero: bool,
}

/// A block of the per-knot data that `QpSparsity` describes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Block {
    A,
    B,
    S,
    R,
    D,
}

impl QpSparsity {
    /// Whether entry (i, j) of `block` may be non-zero.
    pub fn may_be_nonzero(&self, block: Block, i: usize, j: usize) -> bool {
        match block {
            Block::A => self.a.as_ref().is_none_or(|m| m[(i, j)]),
            Block::B => self.b.as_ref().is_none_or(|m| m[(i, j)]),
            Block::S => !self.s_zero,
            Block::R => !self.r_diagonal || i == j,
            Block::D => !self.d_zero,
        }
    }
}

/// v^T M v without a temporary.
fn quadratic_form(m: &DMatrix<f64>, v: &DVector<f64>) -> f64 {
    m.column_iter()
        .zip(v.iter())
        .map(|(col, vj)| vj * col.dot(v))
        .sum()
}

impl OcpQp {
    /// The QP's objective at `sol`: the sum over knots of 1/2 x^T Q x + x^T S^T u + 1/2 u^T R u + q^T x
    /// + r^T u (the constant is not part of the QP). Allocation free.
    pub fn objective(&self, sol: &OcpQpSolution) -> f64 {
        let mut f = 0.0;
        for (k, x) in sol.x.iter().enumerate() {
            f += 0.5 * quadratic_form(&self.q_mat[k], x) + self.q_vec[k].dot(x);
        }
        for (k, u) in sol.u.iter().enumerate() {
            f += 0.5 * quadratic_form(&self.r_mat[k], u) + self.r_vec[k].dot(u);
            let (s, x) = (&self.s_mat[k], &sol.x[k]);
            for i in 0..s.nrows() {
                f += u[i] * s.row(i).tr_dot(x);
            }
        }
        f
    }

    /// The worst violation at `sol` of x_0 = x0, the dynamics and every bound and general row (soft
    /// rows counted like hard ones), in the units of each; 0 for a feasible point.
    pub fn violation(&self, sol: &OcpQpSolution) -> f64 {
        let n = self.dims.n;
        let mut v: f64 = (&sol.x[0] - &self.x0).amax();
        for k in 0..=n {
            let x = &sol.x[k];
            if k < n {
                let u = &sol.u[k];
                v = v.max((&self.a[k] * x + &self.b[k] * u + &self.c[k] - &sol.x[k + 1]).amax());
                for i in 0..self.dims.nu {
                    v = v.max(self.u_lb[k][i] - u[i]).max(u[i] - self.u_ub[k][i]);
                }
            }
            if k >= 1 {
                for i in 0..self.dims.nx {
                    v = v.max(self.x_lb[k][i] - x[i]).max(x[i] - self.x_ub[k][i]);
                }
            }
            let mut g = &self.c_mat[k] * x;
            if k < n {
                g += &self.d_mat[k] * &sol.u[k];
            }
            for i in 0..self.dims.ng[k] {
                v = v.max(self.g_lb[k][i] - g[i]).max(g[i] - self.g_ub[k][i]);
            }
        }
        v
    }

    /// The first entry that breaks `sparsity` (a structural zero holding a non-zero value), as
    /// (block, knot, row, col); allocation free.
    pub fn structural_violation(&self) -> Option<(Block, usize, usize, usize)> {
        let sp = &self.sparsity;
        let check = |block: Block, mats: &[DMatrix<f64>]| {
            for (k, m) in mats.iter().enumerate() {
                for j in 0..m.ncols() {
                    for i in 0..m.nrows() {
                        if m[(i, j)] != 0.0 && !sp.may_be_nonzero(block, i, j) {
                            return Some((block, k, i, j));
                        }
                    }
                }
            }
            None
        };
        check(Block::A, &self.a)
            .or_else(|| check(Block::B, &self.b))
            .or_else(|| check(Block::S, &self.s_mat))
            .or_else(|| check(Block::R, &self.r_mat))
            .or_else(|| check(Block::D, &self.d_mat[..self.dims.n]))
    }

    /// A zero QP (no cost, zero dynamics, no bounds) of the given dimensions.
    pub fn zeros(dims: OcpDims) -> Self {
        let (n, nx, nu) = (dims.n, dims.nx, dims.nu);
        assert_eq!(dims.ng.len(), n + 1, "ng must have one entry per knot");
        let inf = f64::INFINITY;
        OcpQp {
            q_mat: vec![DMatrix::zeros(nx, nx); n + 1],
            s_mat: vec![DMatrix::zeros(nu, nx); n],
            r_mat: vec![DMatrix::zeros(nu, nu); n],
            q_vec: vec![DVector::zeros(nx); n + 1],
            r_vec: vec![DVector::zeros(nu); n],
            a: vec![DMatrix::zeros(nx, nx); n],
            b: vec![DMatrix::zeros(nx, nu); n],
            c: vec![DVector::zeros(nx); n],
            x0: DVector::zeros(nx),
            x_lb: vec![DVector::from_element(nx, -inf); n + 1],
            x_ub: vec![DVector::from_element(nx, inf); n + 1],
            u_lb: vec![DVector::from_element(nu, -inf); n],
            u_ub: vec![DVector::from_element(nu, inf); n],
            c_mat: dims.ng.iter().map(|&g| DMatrix::zeros(g, nx)).collect(),
            d_mat: dims.ng.iter().map(|&g| DMatrix::zeros(g, nu)).collect(),
            g_lb: dims
                .ng
                .iter()
                .map(|&g| DVector::from_element(g, -inf))
                .collect(),
            g_ub: dims
                .ng
                .iter()
                .map(|&g| DVector::from_element(g, inf))
                .collect(),
            g_penalty: dims.ng.iter().map(|&g| DVector::zeros(g)).collect(),
            sparsity: QpSparsity::default(),
            dims,
        }
    }
}

/// Primal and dual solution of an OCP QP.
#[derive(Clone, Debug)]
pub struct OcpQpSolution {
    /// x_k, k = 0..=N
    pub x: Vec<DVector<f64>>,
    /// u_k, k < N
    pub u: Vec<DVector<f64>>,
    /// multipliers of the dynamics x_{k+1} = A x + B u + c, k < N (sign: lagrangian + pi^T (A x + B u + c - x_{k+1}))
    pub pi: Vec<DVector<f64>>,
    /// QP iterations taken by the solver
    pub iterations: usize,
    /// Signed multipliers of the state bounds, k = 0..=N: lam = lam_upper - lam_lower (positive when the
    /// upper bound is active, negative at the lower bound), so stationarity reads
    /// `Q x + S^T u + q + A^T pi_k - pi_{k-1} + lam_x + C^T lam_g = 0`. Entry k = 0 is always zero.
    pub lam_x: Vec<DVector<f64>>,
    /// signed multipliers of the control bounds, k < N (same sign convention)
    pub lam_u: Vec<DVector<f64>>,
    /// signed multipliers of the general constraints, k = 0..=N (same sign convention)
    pub lam_g: Vec<DVector<f64>>,
}

impl OcpQpSolution {
    pub fn zeros(dims: &OcpDims) -> Self {
        OcpQpSolution {
            x: vec![DVector::zeros(dims.nx); dims.n + 1],
            u: vec![DVector::zeros(dims.nu); dims.n],
            pi: vec![DVector::zeros(dims.nx); dims.n],
            iterations: 0,
            lam_x: vec![DVector::zeros(dims.nx); dims.n + 1],
            lam_u: vec![DVector::zeros(dims.nu); dims.n],
            lam_g: dims.ng.iter().map(|&g| DVector::zeros(g)).collect(),
        }
    }

    /// Whether every vector has the length `dims` asks for.
    pub fn matches(&self, dims: &OcpDims) -> bool {
        let (n, nx, nu) = (dims.n, dims.nx, dims.nu);
        let all = |v: &[DVector<f64>], len: usize, size: usize| {
            v.len() == len && v.iter().all(|e| e.len() == size)
        };
        dims.ng.len() == n + 1
            && all(&self.x, n + 1, nx)
            && all(&self.u, n, nu)
            && all(&self.pi, n, nx)
            && all(&self.lam_x, n + 1, nx)
            && all(&self.lam_u, n, nu)
            && self.lam_g.len() == n + 1
            && self.lam_g.iter().zip(&dims.ng).all(|(l, &g)| l.len() == g)
    }

    /// Reallocate for `dims` if the shapes do not match (allocates only on a change of dimensions).
    pub fn ensure_dims(&mut self, dims: &OcpDims) {
        if !self.matches(dims) {
            *self = OcpQpSolution::zeros(dims);
        }
    }

    /// Move every trajectory `fraction` of a knot earlier in time (knot k takes (1 - a) of its own value
    /// and a of knot k+1's; the last knot keeps its value; a is clamped to [0, 1]), as the RTI shifts
    /// its plan, so that a warm start's multipliers stay with the knots they belong to. Knots whose
    /// sizes differ (general rows that change along the horizon) are left as they are. Allocation free.
    pub fn shift_by(&mut self, fraction: f64) {
        let a = fraction.clamp(0.0, 1.0);
        let shift_vecs = |v: &mut [DVector<f64>]| {
            for k in 1..v.len() {
                let (head, tail) = v.split_at_mut(k);
                if head[k - 1].len() == tail[0].len() {
                    head[k - 1].zip_apply(&tail[0], |vk, vk1| *vk = (1.0 - a) * *vk + a * vk1);
                }
            }
        };
        shift_vecs(&mut self.x);
        shift_vecs(&mut self.u);
        shift_vecs(&mut self.pi);
        shift_vecs(&mut self.lam_x);
        shift_vecs(&mut self.lam_u);
        shift_vecs(&mut self.lam_g);
        if let Some(l) = self.lam_x.first_mut() {
            l.fill(0.0);
        }
    }
}

/// A malformed `OcpQp`: shapes that do not match the dimensions, or non-finite data.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum QpDataError {
    /// an entry declared structurally zero by `OcpQp::sparsity` holds a value
    #[error("qp block {block:?} at knot {knot} entry ({row}, {col}) is non-zero but declared structurally zero")]
    StructuralNonzero {
        block: Block,
        knot: usize,
        row: usize,
        col: usize,
    },
    /// `field` at knot `knot` has shape `found`, `expected` was asked for by the dims.
    #[error("qp field '{field}' at knot {knot} has shape {found:?}, expected {expected:?}")]
    Shape {
        field: &'static str,
        knot: usize,
        found: (usize, usize),
        expected: (usize, usize),
    },
    /// `field` has the wrong number of knots.
    #[error("qp field '{field}' has {found} knots, expected {expected}")]
    Knots {
        field: &'static str,
        found: usize,
        expected: usize,
    },
    /// `field` at knot `knot`, entry (`row`, `col`) (`col` = 0 for vectors), is NaN or infinite (bounds
    /// may be +-inf, never NaN).
    #[error("qp field '{field}' at knot {knot} entry ({row}, {col}) is not finite ({value})")]
    NotFinite {
        field: &'static str,
        knot: usize,
        row: usize,
        col: usize,
        value: f64,
    },
}

impl QpDataError {
    /// Whether this is bad numbers (a `NumericalError` status) rather than bad shapes (misuse).
    pub fn is_non_finite(&self) -> bool {
        matches!(self, QpDataError::NotFinite { .. })
    }
}

impl OcpQp {
    /// Check every shape against `dims` and that every number is finite (bounds may be +-inf, never NaN;
    /// a lower bound of +inf or an upper bound of -inf is rejected as well). The first problem found is
    /// returned; shapes are checked before numbers.
    pub fn validate(&self) -> Result<(), QpDataError> {
        let d = &self.dims;
        let (n, nx, nu) = (d.n, d.nx, d.nu);
        if d.ng.len() != n + 1 {
            return Err(QpDataError::Knots {
                field: "dims.ng",
                found: d.ng.len(),
                expected: n + 1,
            });
        }
        fn mats(
            field: &'static str,
            v: &[DMatrix<f64>],
            len: usize,
            shape: impl Fn(usize) -> (usize, usize),
        ) -> Result<(), QpDataError> {
            if v.len() != len {
                return Err(QpDataError::Knots {
                    field,
                    found: v.len(),
                    expected: len,
                });
            }
            for (k, m) in v.iter().enumerate() {
                if m.shape() != shape(k) {
                    return Err(QpDataError::Shape {
                        field,
                        knot: k,
                        found: m.shape(),
                        expected: shape(k),
                    });
                }
            }
            Ok(())
        }
        fn vecs(
            field: &'static str,
            v: &[DVector<f64>],
            len: usize,
            size: impl Fn(usize) -> usize,
        ) -> Result<(), QpDataError> {
            if v.len() != len {
                return Err(QpDataError::Knots {
                    field,
                    found: v.len(),
                    expected: len,
                });
            }
            for (k, e) in v.iter().enumerate() {
                if e.len() != size(k) {
                    return Err(QpDataError::Shape {
                        field,
                        knot: k,
                        found: (e.len(), 1),
                        expected: (size(k), 1),
                    });
                }
            }
            Ok(())
        }
        mats("q_mat", &self.q_mat, n + 1, |_| (nx, nx))?;
        mats("s_mat", &self.s_mat, n, |_| (nu, nx))?;
        mats("r_mat", &self.r_mat, n, |_| (nu, nu))?;
        vecs("q_vec", &self.q_vec, n + 1, |_| nx)?;
        vecs("r_vec", &self.r_vec, n, |_| nu)?;
        mats("a", &self.a, n, |_| (nx, nx))?;
        mats("b", &self.b, n, |_| (nx, nu))?;
        vecs("c", &self.c, n, |_| nx)?;
        vecs("x0", std::slice::from_ref(&self.x0), 1, |_| nx)?;
        vecs("x_lb", &self.x_lb, n + 1, |_| nx)?;
        vecs("x_ub", &self.x_ub, n + 1, |_| nx)?;
        vecs("u_lb", &self.u_lb, n, |_| nu)?;
        vecs("u_ub", &self.u_ub, n, |_| nu)?;
        mats("c_mat", &self.c_mat, n + 1, |k| (d.ng[k], nx))?;
        mats("d_mat", &self.d_mat, n + 1, |k| (d.ng[k], nu))?;
        vecs("g_lb", &self.g_lb, n + 1, |k| d.ng[k])?;
        vecs("g_ub", &self.g_ub, n + 1, |k| d.ng[k])?;
        vecs("g_penalty", &self.g_penalty, n + 1, |k| d.ng[k])?;

        fn finite<'a>(
            field: &'static str,
            v: impl IntoIterator<Item = (&'a [f64], usize)>,
            ok: impl Fn(f64) -> bool,
        ) -> Result<(), QpDataError> {
            let allows_infinity = ok(f64::INFINITY) || ok(f64::NEG_INFINITY);
            for (k, (s, rows)) in v.into_iter().enumerate() {
                // fast path where every entry must be finite: x * 0 is 0 for finite x, NaN otherwise
                if !allows_infinity && s.iter().map(|&x| x * 0.0).sum::<f64>() == 0.0 {
                    continue;
                }
                if let Some((index, &value)) = s.iter().enumerate().find(|(_, &x)| !ok(x)) {
                    let (row, col) = (index % rows.max(1), index / rows.max(1));
                    return Err(QpDataError::NotFinite {
                        field,
                        knot: k,
                        row,
                        col,
                        value,
                    });
                }
            }
            Ok(())
        }
        let fin = |x: f64| x.is_finite();
        let lower = |x: f64| !x.is_nan() && x != f64::INFINITY;
        let upper = |x: f64| !x.is_nan() && x != f64::NEG_INFINITY;
        finite(
            "q_mat",
            self.q_mat.iter().map(|v| (v.as_slice(), v.nrows())),
            fin,
        )?;
        finite(
            "s_mat",
            self.s_mat.iter().map(|v| (v.as_slice(), v.nrows())),
            fin,
        )?;
        finite(
            "r_mat",
            self.r_mat.iter().map(|v| (v.as_slice(), v.nrows())),
            fin,
        )?;
        finite(
            "q_vec",
            self.q_vec.iter().map(|v| (v.as_slice(), v.nrows())),
            fin,
        )?;
        finite(
            "r_vec",
            self.r_vec.iter().map(|v| (v.as_slice(), v.nrows())),
            fin,
        )?;
        finite("a", self.a.iter().map(|v| (v.as_slice(), v.nrows())), fin)?;
        finite("b", self.b.iter().map(|v| (v.as_slice(), v.nrows())), fin)?;
        finite("c", self.c.iter().map(|v| (v.as_slice(), v.nrows())), fin)?;
        finite("x0", [(self.x0.as_slice(), self.x0.len())], fin)?;
        // k = 0 state bounds are ignored (x_0 is fixed), so they are not checked either
        finite(
            "x_lb",
            self.x_lb.iter().skip(1).map(|v| (v.as_slice(), v.nrows())),
            lower,
        )
        .map_err(bump_knot)?;
        finite(
            "x_ub",
            self.x_ub.iter().skip(1).map(|v| (v.as_slice(), v.nrows())),
            upper,
        )
        .map_err(bump_knot)?;
        finite(
            "u_lb",
            self.u_lb.iter().map(|v| (v.as_slice(), v.nrows())),
            lower,
        )?;
        finite(
            "u_ub",
            self.u_ub.iter().map(|v| (v.as_slice(), v.nrows())),
            upper,
        )?;
        finite(
            "c_mat",
            self.c_mat.iter().map(|v| (v.as_slice(), v.nrows())),
            fin,
        )?;
        // D_N multiplies no variable, so it is not checked
        finite(
            "d_mat",
            self.d_mat.iter().take(n).map(|v| (v.as_slice(), v.nrows())),
            fin,
        )?;
        finite(
            "g_lb",
            self.g_lb.iter().map(|v| (v.as_slice(), v.nrows())),
            lower,
        )?;
        finite(
            "g_ub",
            self.g_ub.iter().map(|v| (v.as_slice(), v.nrows())),
            upper,
        )?;
        finite(
            "g_penalty",
            self.g_penalty.iter().map(|v| (v.as_slice(), v.nrows())),
            |x: f64| x.is_finite() && x >= 0.0,
        )?;
        Ok(())
    }

    /// Whether some lower bound of a hard row or bound exceeds its upper bound (the QP is then
    /// trivially infeasible; a soft row's slacks can cover crossed bounds).
    pub fn has_crossed_bounds(&self) -> bool {
        let crossed = |lb: &[DVector<f64>], ub: &[DVector<f64>], skip: usize| {
            lb.iter()
                .zip(ub)
                .skip(skip)
                .any(|(l, u)| l.iter().zip(u.iter()).any(|(a, b)| a > b))
        };
        let g_crossed = self
            .g_lb
            .iter()
            .zip(&self.g_ub)
            .zip(&self.g_penalty)
            .any(|((l, u), p)| (0..l.len()).any(|i| l[i] > u[i] && p[i] == 0.0));
        crossed(&self.x_lb, &self.x_ub, 1) || crossed(&self.u_lb, &self.u_ub, 0) || g_crossed
    }
}

fn bump_knot(e: QpDataError) -> QpDataError {
    match e {
        QpDataError::NotFinite {
            field,
            knot,
            row,
            col,
            value,
        } => QpDataError::NotFinite {
            field,
            knot: knot + 1,
            row,
            col,
            value,
        },
        other => other,
    }
}
