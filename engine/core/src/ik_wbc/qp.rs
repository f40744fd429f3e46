//! `Qp`: the baseline's one-step QP in Clarabel's standard form, built once with its sparsity pattern;
//! `assembly` refills the dense data every tick and `solve` copies it into the solver in place.
use crate::ocp::OcpError;
use crate::qp::clarabel::{csc_from, map_status, update_in_place};
use crate::qp::{ClarabelSettings, QpStatus};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSolver, IPSolver, SupportedConeT};
use nalgebra::{DMatrix, DVector};

/// The QP in Clarabel's standard form, built once; every tick refills the values in place.
/// Variables z = [u (nu), s (nc)]; rows (all in the nonnegative cone): u <= ub (nu), -u <= -lb (nu),
/// collision dampers (nc, dense in u), -s <= 0 (nc). Inactive damper rows keep their pattern with
/// zero coefficients and b = 1.
pub(super) struct Qp {
    pub(super) nu: usize,
    pub(super) nc: usize,
    /// dense Hessian and gradient of 1/2 z^T H z + g^T z
    pub(super) h: DMatrix<f64>,
    pub(super) g: DVector<f64>,
    /// g as Clarabel takes it
    q_buf: Vec<f64>,
    /// dense constraint matrix and right-hand side
    pub(super) a: DMatrix<f64>,
    pub(super) b: Vec<f64>,
    p_csc: CscMatrix<f64>,
    /// (row, col) of each nonzero of P and A in CSC order
    p_idx: Vec<(usize, usize)>,
    a_csc: CscMatrix<f64>,
    a_idx: Vec<(usize, usize)>,
    solver: DefaultSolver<f64>,
}

impl Qp {
    pub(super) fn new(nu: usize, nc: usize, max_iter: u32) -> Result<Qp, OcpError> {
        let n = nu + nc;
        let m = 2 * nu + 2 * nc;
        let mut pe = Vec::new();
        for j in 0..nu {
            for i in 0..=j {
                pe.push((i, j));
            }
        }
        for c in 0..nc {
            pe.push((nu + c, nu + c));
        }
        let mut ae = Vec::new();
        for i in 0..nu {
            ae.push((i, i));
            ae.push((nu + i, i));
        }
        for c in 0..nc {
            let r = 2 * nu + c;
            for j in 0..nu {
                ae.push((r, j));
            }
            ae.push((r, nu + c));
            ae.push((2 * nu + nc + c, nu + c));
        }
        let (mut p_csc, p_idx) =
            csc_from(n, n, pe.into_iter().map(|(r, c)| (r, c, (r, c))).collect());
        let (mut a_csc, a_idx) =
            csc_from(m, n, ae.into_iter().map(|(r, c)| (r, c, (r, c))).collect());
        // a valid placeholder problem: P = I, A = the bound rows, b = 1
        for (v, &(r, c)) in p_csc.nzval.iter_mut().zip(&p_idx) {
            *v = if r == c { 1.0 } else { 0.0 };
        }
        let mut a = DMatrix::zeros(m, n);
        for i in 0..nu {
            a[(i, i)] = 1.0;
            a[(nu + i, i)] = -1.0;
        }
        for c in 0..nc {
            a[(2 * nu + c, nu + c)] = -1.0;
            a[(2 * nu + nc + c, nu + c)] = -1.0;
        }
        for (v, &(r, c)) in a_csc.nzval.iter_mut().zip(&a_idx) {
            *v = a[(r, c)];
        }
        let b = vec![1.0; m];
        // equilibration off: Clarabel keeps the scaling of the first data when updating in place, and
        // rows that are inactive (all zero) at build time would get a meaningless scale. Iterative
        // refinement on, as Clarabel's default (the MPC's backend turns it off)
        let settings = ClarabelSettings {
            max_iter,
            iterative_refinement: true,
            equilibrate: false,
            ..ClarabelSettings::default()
        };
        settings
            .validate()
            .map_err(|e| OcpError::Settings(format!("ik-wbc: qp settings: {e}")))?;
        let settings = settings.to_clarabel();
        let cones = [SupportedConeT::NonnegativeConeT(m)];
        let solver = DefaultSolver::new(&p_csc, &vec![0.0; n], &a_csc, &b, &cones, settings)
            .map_err(|e| OcpError::Settings(format!("ik-wbc: cannot build the qp: {e:?}")))?;
        Ok(Qp {
            nu,
            nc,
            h: DMatrix::zeros(n, n),
            g: DVector::zeros(n),
            q_buf: vec![0.0; n],
            a,
            b,
            p_csc,
            p_idx,
            a_csc,
            a_idx,
            solver,
        })
    }

    /// Copy the dense data into the solver and solve; returns the status and the iterations.
    pub(super) fn solve(&mut self) -> (QpStatus, usize) {
        for (v, &(r, c)) in self.p_csc.nzval.iter_mut().zip(&self.p_idx) {
            *v = 0.5 * (self.h[(r, c)] + self.h[(c, r)]);
        }
        for (v, &(r, c)) in self.a_csc.nzval.iter_mut().zip(&self.a_idx) {
            *v = self.a[(r, c)];
        }
        let finite = self.p_csc.nzval.iter().all(|v| v.is_finite())
            && self.a_csc.nzval.iter().all(|v| v.is_finite())
            && self.g.iter().all(|v| v.is_finite())
            && self.b.iter().all(|v| v.is_finite());
        if !finite {
            return (QpStatus::NumericalError, 0);
        }
        self.q_buf.copy_from_slice(self.g.as_slice());
        if !update_in_place(
            &mut self.solver,
            &self.p_csc.nzval,
            &self.q_buf,
            &self.a_csc.nzval,
            &self.b,
        ) {
            return (QpStatus::NumericalError, 0);
        }
        self.solver.solve();
        let s = &self.solver.solution;
        let mut status = map_status(s.status);
        if status.is_usable() && !s.x.iter().all(|v| v.is_finite()) {
            status = QpStatus::NumericalError;
        }
        (status, s.iterations as usize)
    }

    pub(super) fn solution(&self) -> &[f64] {
        &self.solver.solution.x
    }
}
