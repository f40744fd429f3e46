//! ClarabelBackend: the update path equals a fresh build, analytic solutions, infeasibility, bad data.
mod common;
use nalgebra::{DMatrix, DVector};
use wbmpc_core::qp::dump::{max_primal_diff, synthetic_qp, SyntheticSpec};
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, OcpDims, OcpQp, OcpQpSolution, QpBackend, QpStatus,
};

fn backend() -> ClarabelBackend {
    ClarabelBackend::new(ClarabelSettings::default()).unwrap()
}

/// min 1/2 r u^2 + 1/2 qn x1^2  s.t.  x1 = x0 + u, with x0 = 1, r = qn = 1.
fn scalar_qp() -> OcpQp {
    let mut qp = OcpQp::zeros(OcpDims {
        n: 1,
        nx: 1,
        nu: 1,
        ng: vec![0, 0],
    });
    qp.r_mat[0][(0, 0)] = 1.0;
    qp.q_mat[1][(0, 0)] = 1.0;
    qp.a[0][(0, 0)] = 1.0;
    qp.b[0][(0, 0)] = 1.0;
    qp.x0[0] = 1.0;
    qp
}

#[test]
fn scalar_qp_unconstrained_matches_analytic_solution() {
    let qp = scalar_qp();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(backend().solve(&qp, &mut sol), QpStatus::Solved);
    // u = -qn x0 / (r + qn) = -0.5, x1 = 0.5, pi_0 = qn x1 = 0.5
    assert!((sol.u[0][0] + 0.5).abs() < 1e-7, "u0 = {}", sol.u[0][0]);
    assert!((sol.x[1][0] - 0.5).abs() < 1e-7);
    assert!((sol.x[0][0] - 1.0).abs() < 1e-9);
    assert!((sol.pi[0][0] - 0.5).abs() < 1e-6, "pi0 = {}", sol.pi[0][0]);
}

#[test]
fn scalar_qp_with_active_lower_bound_matches_analytic_solution() {
    let mut qp = scalar_qp();
    qp.u_lb[0][0] = -0.2;
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(backend().solve(&qp, &mut sol), QpStatus::Solved);
    assert!((sol.u[0][0] + 0.2).abs() < 1e-7);
    assert!((sol.x[1][0] - 0.8).abs() < 1e-7);
    assert!((sol.pi[0][0] - 0.8).abs() < 1e-6);
    // r u + b pi + lam = 0 -> lam = -0.6 (negative: the lower side is active)
    assert!(
        (sol.lam_u[0][0] + 0.6).abs() < 1e-6,
        "lam_u = {}",
        sol.lam_u[0][0]
    );
}

/// Double integrator steered to rest: min sum 1/2 u^2 + 1/2 x_N^T (1e6 I) x_N. With the terminal weight
/// this large the answer is the minimum-energy control that reaches the origin, known in closed form.
#[test]
fn minimum_energy_double_integrator_matches_closed_form() {
    let (n, dt) = (10usize, 0.1);
    let mut qp = OcpQp::zeros(OcpDims {
        n,
        nx: 2,
        nu: 1,
        ng: vec![0; n + 1],
    });
    for k in 0..n {
        qp.a[k] = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        qp.b[k] = DMatrix::from_row_slice(2, 1, &[0.5 * dt * dt, dt]);
        qp.r_mat[k][(0, 0)] = 1.0;
    }
    qp.q_mat[n] = DMatrix::identity(2, 2) * 1e8;
    qp.x0 = DVector::from_vec(vec![1.0, 0.0]);
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(backend().solve(&qp, &mut sol), QpStatus::Solved);
    // minimum-norm u with G u = -A^N x0, G = [A^{N-1} B, ..., B]: u = -G^T (G G^T)^-1 A^N x0
    let a = qp.a[0].clone();
    let b = qp.b[0].clone();
    let mut g = DMatrix::zeros(2, n);
    let mut ak = DMatrix::identity(2, 2);
    for k in (0..n).rev() {
        g.set_column(k, &(&ak * &b).column(0));
        ak = &a * &ak;
    }
    let an_x0 = &ak * &qp.x0;
    let u = -g.transpose() * (&g * g.transpose()).try_inverse().unwrap() * an_x0;
    for k in 0..n {
        assert!(
            (sol.u[k][0] - u[k]).abs() < 1e-4,
            "u[{k}] = {} expected {}",
            sol.u[k][0],
            u[k]
        );
    }
    assert!(sol.x[n].amax() < 1e-5);
}

#[test]
fn update_path_equals_fresh_build() {
    let spec = SyntheticSpec::reference(20);
    let qp_a = synthetic_qp(&spec, 1);
    let qp_b = synthetic_qp(&spec, 2);
    let mut updated = backend();
    let mut sol = OcpQpSolution::zeros(&qp_a.dims);
    assert_eq!(updated.solve(&qp_a, &mut sol), QpStatus::Solved);
    assert_eq!(updated.solve(&qp_b, &mut sol), QpStatus::Solved);
    assert_eq!(
        updated.rebuilds(),
        1,
        "the second solve must update in place"
    );

    let mut fresh = backend();
    let mut sol_fresh = OcpQpSolution::zeros(&qp_b.dims);
    assert_eq!(fresh.solve(&qp_b, &mut sol_fresh), QpStatus::Solved);

    let f1 = updated.standard_form().unwrap();
    let f2 = fresh.standard_form().unwrap();
    let (p1, q1, a1, b1) = (f1.p, f1.q, f1.a, f1.b);
    let (p2, q2, a2, b2) = (f2.p, f2.q, f2.a, f2.b);
    assert_eq!(p1.colptr, p2.colptr);
    assert_eq!(p1.rowval, p2.rowval);
    assert_eq!(p1.nzval, p2.nzval);
    assert_eq!(a1.colptr, a2.colptr);
    assert_eq!(a1.rowval, a2.rowval);
    assert_eq!(a1.nzval, a2.nzval);
    assert_eq!(q1, q2);
    assert_eq!(b1, b2);
    // the same data; the solver updated in place keeps what it set up for qp_a (its equilibration),
    // so the two differ by up to the solver's accuracy at its default tolerances (2e-5 measured)
    let diff = max_primal_diff(&sol, &sol_fresh);
    assert!(diff < 1e-4, "updated and fresh solutions differ by {diff}");
    let (mut updated, mut fresh) = (common::tight_clarabel(), common::tight_clarabel());
    assert_eq!(updated.solve(&qp_a, &mut sol), QpStatus::Solved);
    assert_eq!(updated.solve(&qp_b, &mut sol), QpStatus::Solved);
    assert_eq!(fresh.solve(&qp_b, &mut sol_fresh), QpStatus::Solved);
    let diff = max_primal_diff(&sol, &sol_fresh);
    assert!(diff < 1e-6, "at tight tolerances: {diff}");
}

#[test]
fn change_of_finite_bounds_rebuilds_and_still_solves() {
    let spec = SyntheticSpec::reference(8);
    let qp = synthetic_qp(&spec, 3);
    let mut b = backend();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::Solved);
    let mut qp2 = qp.clone();
    qp2.u_lb[2][0] = f64::NEG_INFINITY;
    assert_eq!(b.solve(&qp2, &mut sol), QpStatus::Solved);
    assert_eq!(b.rebuilds(), 2);
    let mut sol2 = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(backend().solve(&qp2, &mut sol2), QpStatus::Solved);
    assert!(max_primal_diff(&sol, &sol2) < 1e-6);
}

/// Every bound satisfied only by a reachable x_1: x_1[3] >= x0[3] + 100 cannot be reached with |u| <= 1.
pub fn unreachable_bound_qp() -> OcpQp {
    let spec = SyntheticSpec::reference(10);
    let mut qp = synthetic_qp(&spec, 4);
    qp.x_lb[2][3] = qp.x0[3] + 100.0;
    qp.x_ub[2][3] = qp.x0[3] + 101.0;
    qp
}

#[test]
fn unreachable_state_bound_is_reported_primal_infeasible() {
    let qp = unreachable_bound_qp();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(backend().solve(&qp, &mut sol), QpStatus::PrimalInfeasible);
}

#[test]
fn crossed_bounds_are_reported_primal_infeasible() {
    let mut qp = scalar_qp();
    qp.u_lb[0][0] = 1.0;
    qp.u_ub[0][0] = 0.5;
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(backend().solve(&qp, &mut sol), QpStatus::PrimalInfeasible);
}

#[test]
fn nan_in_data_gives_numerical_error_naming_the_field() {
    let spec = SyntheticSpec::reference(5);
    let mut qp = synthetic_qp(&spec, 5);
    let mut b = backend();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::Solved);
    qp.b[3][(2, 4)] = f64::NAN;
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::NumericalError);
    let msg = b.last_data_error().unwrap().to_string();
    assert_eq!(
        msg,
        "qp field 'b' at knot 3 entry (2, 4) is not finite (NaN)"
    );
    // a NaN bound is bad data too, an infinite one is not
    qp.b[3][(2, 4)] = 0.1;
    qp.x_ub[4][0] = f64::NAN;
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::NumericalError);
    qp.x_ub[4][0] = f64::INFINITY;
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::Solved);
}

#[test]
fn wrong_shapes_are_an_error_from_try_solve() {
    let mut qp = scalar_qp();
    qp.a[0] = DMatrix::zeros(2, 1);
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    let err = backend().try_solve(&qp, &mut sol).unwrap_err();
    assert_eq!(
        err.to_string(),
        "qp field 'a' at knot 0 has shape (2, 1), expected (1, 1)"
    );
    assert_eq!(backend().solve(&qp, &mut sol), QpStatus::NumericalError);
}

#[test]
fn settings_are_validated() {
    let s = ClarabelSettings {
        max_iter: 0,
        ..Default::default()
    };
    assert_eq!(
        ClarabelBackend::new(s).err().unwrap().to_string(),
        "invalid qp solver setting 'max_iter' = 0: must be at least 1"
    );
    let s = ClarabelSettings {
        time_limit_s: f64::NAN,
        ..Default::default()
    };
    assert!(ClarabelBackend::new(s).is_err());
    let s = ClarabelSettings {
        tol_gap: 0.0,
        ..Default::default()
    };
    assert!(ClarabelBackend::new(s).is_err());
}

#[test]
fn iteration_limit_is_reported() {
    let qp = synthetic_qp(&SyntheticSpec::reference(20), 6);
    let mut b = ClarabelBackend::new(ClarabelSettings {
        max_iter: 2,
        ..Default::default()
    })
    .unwrap();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(b.solve(&qp, &mut sol), QpStatus::MaxIterations);
}
