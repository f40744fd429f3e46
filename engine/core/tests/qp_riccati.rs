//! RiccatiBackend against ClarabelBackend on seeded random OCP QPs, plus infeasibility, NaN and
//! warm-start behaviour. Both solvers run at tight tolerances here, so that "the same solution to
//! 1e-6" measures agreement and not the stopping rule (at the default tolerances Clarabel itself moves
//! by up to 4e-6 on these QPs).
mod common;
use common::{solve_cold, tight_clarabel, tight_riccati, tight_riccati_settings};
use wbmpc_core::qp::dump::{max_primal_diff, synthetic_next_tick, synthetic_qp, SyntheticSpec};
use wbmpc_core::qp::{
    OcpDims, OcpQp, OcpQpSolution, QpBackend, QpStatus, RiccatiBackend, RiccatiSettings,
};

/// Solve with both; same status class, and the same primal solution to 1e-6 when solved.
fn compare(qp: &OcpQp, what: &str) -> (QpStatus, usize) {
    let (sc, sol_c) = solve_cold(qp, &mut tight_clarabel());
    let mut r = tight_riccati();
    let (sr, sol_r) = solve_cold(qp, &mut r);
    assert_eq!(
        sc.class(),
        sr.class(),
        "{what}: clarabel {sc:?}, riccati {sr:?} ({:?})",
        r.info()
    );
    if sc.is_usable() {
        let d = max_primal_diff(&sol_c, &sol_r);
        assert!(
            d < 1e-6,
            "{what}: primal solutions differ by {d:e} ({:?})",
            r.info()
        );
    }
    (sr, r.info().iterations)
}

#[test]
fn random_reference_size_qps_match_clarabel() {
    let spec = SyntheticSpec::reference(20);
    let mut its = Vec::new();
    for seed in 0..20 {
        let (st, it) = compare(&synthetic_qp(&spec, seed), &format!("seed {seed}"));
        assert_eq!(st, QpStatus::Solved);
        its.push(it);
    }
    eprintln!("riccati iterations: {its:?}");
}

#[test]
fn random_small_qps_of_varied_shapes_match_clarabel() {
    for seed in 0..60u64 {
        let s = seed as usize;
        let nx = 1 + s % 4;
        let spec = SyntheticSpec {
            n: 1 + s % 7,
            nx,
            nu: 1 + s % 3,
            x_bounded: 0..(s % 3).min(nx),
            ng: s % 3,
            gradient_scale: 0.5 + (seed % 5) as f64,
        };
        let _ = compare(
            &synthetic_qp(&spec, 100 + seed),
            &format!("small seed {seed} {spec:?}"),
        );
    }
}

#[test]
fn qps_without_any_bound_match_clarabel() {
    for seed in 0..5 {
        let mut spec = SyntheticSpec::reference(10);
        spec.x_bounded = 0..0;
        spec.ng = 0;
        let mut qp = synthetic_qp(&spec, 200 + seed);
        for k in 0..qp.dims.n {
            qp.u_lb[k].fill(f64::NEG_INFINITY);
            qp.u_ub[k].fill(f64::INFINITY);
        }
        let (st, it) = compare(&qp, &format!("unbounded seed {seed}"));
        assert_eq!(st, QpStatus::Solved);
        assert!(
            it <= 2,
            "an equality-constrained QP is one Newton step, took {it}"
        );
    }
}

/// x_2[3] >= x0[3] + 100 cannot be reached with the bounded controls.
fn unreachable_bound_qp(seed: u64) -> OcpQp {
    let mut qp = synthetic_qp(&SyntheticSpec::reference(10), seed);
    qp.x_lb[2][3] = qp.x0[3] + 100.0;
    qp.x_ub[2][3] = qp.x0[3] + 101.0;
    qp
}

#[test]
fn infeasible_qps_are_reported_primal_infeasible() {
    for seed in 0..5 {
        let qp = unreachable_bound_qp(seed);
        let (st, _) = compare(&qp, &format!("infeasible seed {seed}"));
        assert_eq!(st, QpStatus::PrimalInfeasible);
    }
    // a general row that contradicts a state bound at the same knot
    let mut qp = synthetic_qp(&SyntheticSpec::reference(6), 9);
    qp.c_mat[3].fill(0.0);
    qp.c_mat[3][(0, 3)] = 1.0;
    qp.g_ub[3][0] = qp.x_lb[3][3] - 0.5;
    let (st, _) = compare(&qp, "row against bound");
    assert_eq!(st, QpStatus::PrimalInfeasible);
}

#[test]
fn nan_gives_numerical_error_and_the_backend_recovers() {
    let mut qp = synthetic_qp(&SyntheticSpec::reference(8), 21);
    let mut r = RiccatiBackend::new(RiccatiSettings::default()).unwrap();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(r.solve(&qp, &mut sol), QpStatus::Solved);
    let good = sol.clone();
    for field in 0..4 {
        let mut bad = qp.clone();
        match field {
            0 => bad.a[2][(1, 1)] = f64::NAN,
            1 => bad.q_vec[5][0] = f64::NAN,
            2 => bad.u_lb[0][3] = f64::NAN,
            _ => bad.x0[0] = f64::INFINITY,
        }
        assert_eq!(
            r.solve(&bad, &mut sol),
            QpStatus::NumericalError,
            "field {field}"
        );
        assert!(r.last_data_error().is_some());
    }
    // a NaN warm start is ignored (cold start), and the answer is the same as before
    sol.x[3][2] = f64::NAN;
    assert_eq!(r.solve(&qp, &mut sol), QpStatus::Solved);
    assert!(!r.info().warm_started);
    assert!(max_primal_diff(&sol, &good) < 1e-6);
    // huge but finite numbers do not panic either
    qp.q_mat[4][(0, 0)] = 1e300;
    let st = r.solve(&qp, &mut sol);
    assert!(
        matches!(
            st,
            QpStatus::Solved | QpStatus::ReducedAccuracy | QpStatus::NumericalError
        ),
        "{st:?}"
    );
}

#[test]
fn warm_and_cold_start_give_the_same_solution_and_warm_is_faster() {
    let spec = SyntheticSpec::reference(20);
    let (mut its_cold, mut its_warm) = (0, 0);
    for seed in 0..8 {
        let qp = synthetic_qp(&spec, 300 + seed);
        let mut r = tight_riccati();
        let (st, prev) = solve_cold(&qp, &mut r);
        assert_eq!(st, QpStatus::Solved);
        let qp2 = synthetic_next_tick(&qp, seed, 0.02);
        let (st_c, sol_c) = solve_cold(&qp2, &mut r);
        its_cold += r.info().iterations;
        // the previous solution of a slightly moved QP: primal and dual warm start; at these tight
        // tolerances the warm start needs more than the default 8 iterations of budget
        let mut w = RiccatiBackend::new(RiccatiSettings {
            warm_start: true,
            warm_start_primal: true,
            warm_start_max_iter: 15,
            ..tight_riccati_settings()
        })
        .unwrap();
        let mut sol_w = prev.clone();
        let st_w = w.solve(&qp2, &mut sol_w);
        assert!(w.info().warm_started, "seed {seed}: {:?}", w.info());
        its_warm += w.info().iterations;
        assert_eq!(st_c, st_w);
        let d = max_primal_diff(&sol_c, &sol_w);
        assert!(d < 1e-6, "seed {seed}: warm and cold differ by {d:e}");
    }
    eprintln!("iterations cold {its_cold}, warm {its_warm}");
    assert!(its_warm < its_cold, "warm {its_warm} vs cold {its_cold}");
}

#[test]
fn default_warm_start_keeps_the_solution_and_cools_down_after_a_failure() {
    let spec = SyntheticSpec::reference(20);
    let qp = synthetic_qp(&spec, 310);
    let qp2 = synthetic_next_tick(&qp, 3, 0.02);
    let mut r = RiccatiBackend::new(RiccatiSettings::default()).unwrap();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(r.solve(&qp, &mut sol), QpStatus::Solved);
    let mut cold_sol = OcpQpSolution::zeros(&qp.dims);
    let mut c = RiccatiBackend::new(RiccatiSettings {
        warm_start: false,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(c.solve(&qp2, &mut cold_sol), QpStatus::Solved);
    assert_eq!(r.solve(&qp2, &mut sol), QpStatus::Solved);
    assert!(r.info().warm_started || r.info().cold_retry);
    assert!(max_primal_diff(&sol, &cold_sol) < 1e-5);
    // a warm start that fails (a budget of one iteration) is retried cold, and the next
    // `warm_start_cooldown` solves start cold
    let mut f = RiccatiBackend::new(RiccatiSettings {
        warm_start_max_iter: 1,
        ..Default::default()
    })
    .unwrap();
    let mut s = sol.clone();
    assert_eq!(f.solve(&qp2, &mut s), QpStatus::Solved);
    assert!(f.info().cold_retry);
    for _ in 0..f.settings().warm_start_cooldown {
        assert_eq!(f.solve(&qp2, &mut s), QpStatus::Solved);
        assert!(!f.info().warm_started && !f.info().cold_retry);
    }
    assert_eq!(f.solve(&qp2, &mut s), QpStatus::Solved);
    assert!(
        f.info().cold_retry,
        "warm starts are tried again after the cooldown"
    );
}

#[test]
fn a_warm_start_from_a_different_problem_falls_back_safely() {
    let spec = SyntheticSpec::reference(12);
    let qp = synthetic_qp(&spec, 400);
    let other = synthetic_qp(&spec, 401);
    let (_, sol_other) = solve_cold(&other, &mut tight_riccati());
    let (_, sol_ref) = solve_cold(&qp, &mut tight_riccati());
    let mut w = RiccatiBackend::new(RiccatiSettings {
        warm_start: true,
        warm_start_primal: true,
        ..tight_riccati_settings()
    })
    .unwrap();
    let mut sol = sol_other;
    // a wildly wrong warm start: far outside the bounds, huge multipliers
    for x in sol.x.iter_mut().skip(1) {
        x.fill(50.0);
    }
    for l in sol.lam_u.iter_mut() {
        l.fill(1e6);
    }
    assert_eq!(w.solve(&qp, &mut sol), QpStatus::Solved);
    assert!(max_primal_diff(&sol, &sol_ref) < 1e-6);
}

/// A warm start from another problem's solution either takes long steps at once or is abandoned at
/// its first short step (`warm_start_min_step`) instead of spending its whole budget; the answer is
/// the cold start's either way.
#[test]
fn a_warm_start_that_crawls_is_abandoned_at_its_first_short_step() {
    let spec = SyntheticSpec::reference(20);
    let warm = |min_step: f64| {
        RiccatiBackend::new(RiccatiSettings {
            warm_start: true,
            warm_start_max_iter: 6,
            warm_start_min_step: min_step,
            // always try the warm start: this test is about abandoning it
            warm_start_residual_ratio: f64::INFINITY,
            ..tight_riccati_settings()
        })
        .unwrap()
    };
    let mut saved = 0;
    for seed in 0..12u64 {
        let qp = synthetic_qp(&spec, 600 + seed);
        let (_, sol_other) = solve_cold(&synthetic_qp(&spec, 700 + seed), &mut tight_riccati());
        let (st_ref, sol_ref) = solve_cold(&qp, &mut tight_riccati());
        let (mut patient, mut quick) = (warm(0.0), warm(0.3));
        let (mut s_patient, mut s_quick) = (sol_other.clone(), sol_other.clone());
        assert_eq!(patient.solve(&qp, &mut s_patient), st_ref);
        assert_eq!(quick.solve(&qp, &mut s_quick), st_ref);
        let (p, q) = (patient.info(), quick.info());
        assert!(
            q.warm_iterations <= p.warm_iterations,
            "seed {seed}: {q:?} vs {p:?}"
        );
        if q.cold_retry && q.warm_iterations < p.warm_iterations {
            saved += p.warm_iterations - q.warm_iterations;
        }
        assert!(max_primal_diff(&s_quick, &sol_ref) < 1e-6, "seed {seed}");
        assert!(max_primal_diff(&s_patient, &sol_ref) < 1e-6, "seed {seed}");
    }
    assert!(saved > 0, "no warm start was abandoned early");
}

#[test]
fn iteration_limit_and_early_exit() {
    let qp = synthetic_qp(&SyntheticSpec::reference(20), 500);
    let mut r = RiccatiBackend::new(RiccatiSettings {
        max_iter: 2,
        warm_start: false,
        ..Default::default()
    })
    .unwrap();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(r.solve(&qp, &mut sol), QpStatus::MaxIterations);
    // a loose tolerance stops earlier than the default one
    let mut loose = RiccatiBackend::new(RiccatiSettings {
        tol: 1e-5,
        tol_comp: 1e-6,
        warm_start: false,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(loose.solve(&qp, &mut sol), QpStatus::Solved);
    let mut strict = tight_riccati();
    let mut sol2 = OcpQpSolution::zeros(&qp.dims);
    assert_eq!(strict.solve(&qp, &mut sol2), QpStatus::Solved);
    assert!(loose.info().iterations < strict.info().iterations);
    assert!(max_primal_diff(&sol, &sol2) < 1e-2);
}

#[test]
fn settings_and_shapes_are_validated() {
    assert!(RiccatiBackend::new(RiccatiSettings {
        max_iter: 0,
        ..Default::default()
    })
    .is_err());
    assert!(RiccatiBackend::new(RiccatiSettings {
        tol: -1.0,
        ..Default::default()
    })
    .is_err());
    assert!(RiccatiBackend::new(RiccatiSettings {
        fraction_to_boundary: 1.0,
        ..Default::default()
    })
    .is_err());
    assert!(RiccatiBackend::new(RiccatiSettings {
        warm_start_min_step: f64::NAN,
        ..Default::default()
    })
    .is_err());
    let e = RiccatiBackend::new(RiccatiSettings {
        reduced_tol: 1e-12,
        ..Default::default()
    })
    .err()
    .unwrap();
    assert_eq!(
        e.to_string(),
        "invalid qp solver setting 'reduced_tol' = 0.000000000001: must not be smaller than tol"
    );
    let mut qp = OcpQp::zeros(OcpDims {
        n: 2,
        nx: 2,
        nu: 1,
        ng: vec![0, 0, 0],
    });
    qp.b.pop();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    let err = tight_riccati().try_solve(&qp, &mut sol).unwrap_err();
    assert_eq!(err.to_string(), "qp field 'b' has 1 knots, expected 2");
}

#[test]
fn solution_buffers_of_other_dims_are_resized() {
    let qp = synthetic_qp(&SyntheticSpec::reference(5), 600);
    let mut sol = OcpQpSolution::zeros(&OcpDims {
        n: 3,
        nx: 2,
        nu: 1,
        ng: vec![0; 4],
    });
    let mut r = RiccatiBackend::new(RiccatiSettings::default()).unwrap();
    assert_eq!(r.solve(&qp, &mut sol), QpStatus::Solved);
    assert!(sol.matches(&qp.dims));
}

/// Regression: ReducedAccuracy was once given at a stall with mean complementarity 1.6e-6 while one
/// pair sat at 3e-4 (primal off by 5e-2). Whatever the iteration limit, a usable status must mean a
/// solution near the converged one.
#[test]
fn reduced_accuracy_at_the_iteration_limit_is_close_to_the_solution() {
    for seed in 0..6 {
        let qp = synthetic_qp(&SyntheticSpec::reference(20), 800 + seed);
        let (_, exact) = solve_cold(&qp, &mut tight_riccati());
        for max_iter in 1..12 {
            let mut r = RiccatiBackend::new(RiccatiSettings {
                max_iter,
                warm_start: false,
                ..Default::default()
            })
            .unwrap();
            let mut s = OcpQpSolution::zeros(&qp.dims);
            let st = r.solve(&qp, &mut s);
            // an iterate accepted at the budget is a point near the central path at mean
            // complementarity <= budget_tol (1e-3): off by about its square root
            let bound = if st == QpStatus::BudgetLimited {
                0.1
            } else {
                1e-2
            };
            if st.is_usable() {
                let d = max_primal_diff(&s, &exact);
                assert!(
                    d < bound,
                    "seed {seed}, max_iter {max_iter}: {st:?} but {d:e} from the solution"
                );
            }
        }
    }
}
