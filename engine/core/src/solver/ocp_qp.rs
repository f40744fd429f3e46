//! The OCP-structured quadratic program that one RTI iteration solves, and the `QpBackend` trait
//! that every QP solver (Clarabel, the Riccati interior point) implements.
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
}

impl OcpQp {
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
}

impl OcpQpSolution {
    pub fn zeros(dims: &OcpDims) -> Self {
        OcpQpSolution {
            x: vec![DVector::zeros(dims.nx); dims.n + 1],
            u: vec![DVector::zeros(dims.nu); dims.n],
            pi: vec![DVector::zeros(dims.nx); dims.n],
            iterations: 0,
        }
    }
}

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

/// A QP solver for `OcpQp`. Implementations keep their workspace between calls (built on the first
/// call for a given `OcpDims`, then updated in place).
pub trait QpBackend: Send {
    /// A short name for logs and benchmarks, e.g. "clarabel".
    fn name(&self) -> &'static str;
    /// Solve `qp`, writing the solution into `sol` (which also holds the warm start, if the backend uses one).
    fn solve(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution) -> QpStatus;
}
