//! Soft general rows (`OcpQp::g_penalty`, an exact L1 penalty on their violation): the Riccati
//! interior point against Clarabel (which models each soft side with an explicit slack variable), on
//! seeded random OCP QPs whose soft rows are satisfiable, and on ones whose rows could not all hold
//! (the hard QP is primal infeasible, the soft one is solved, with the violation the penalty buys).
mod common;
use common::{solve_cold, tight_clarabel, tight_riccati, tight_riccati_settings};
use wbmpc_core::qp::dump::{max_primal_diff, synthetic_qp, SyntheticSpec};
use wbmpc_core::qp::{OcpQp, OcpQpSolution, QpBackend, QpStatus, RiccatiBackend, RiccatiSettings};

/// The value of general row `r` at knot `k` of `sol`.
fn row_value(qp: &OcpQp, sol: &OcpQpSolution, k: usize, r: usize) -> f64 {
    let mut g = qp.c_mat[k].row(r).transpose().dot(&sol.x[k]);
    if k < qp.dims.n {
        g += qp.d_mat[k].row(r).transpose().dot(&sol.u[k]);
    }
    g
}

/// The sum of every general row's violation of its bounds at `sol`.
fn total_violation(qp: &OcpQp, sol: &OcpQpSolution) -> f64 {
    let mut v = 0.0;
    for k in 0..=qp.dims.n {
        for r in 0..qp.dims.ng[k] {
            let g = row_value(qp, sol, k, r);
            v += (qp.g_lb[k][r] - g).max(0.0) + (g - qp.g_ub[k][r]).max(0.0);
        }
    }
    v
}

fn soften(qp: &mut OcpQp, rho: f64) {
    for p in qp.g_penalty.iter_mut() {
        p.fill(rho);
    }
}

/// Satisfiable rows with a penalty above their multipliers: the soft QP has the hard QP's solution,
/// in both backends.
#[test]
fn satisfiable_soft_rows_give_the_hard_solution() {
    for seed in 0..6 {
        let hard = synthetic_qp(&SyntheticSpec::reference(20), 900 + seed);
        let (st, sol_hard) = solve_cold(&hard, &mut tight_clarabel());
        assert_eq!(st, QpStatus::Solved, "seed {seed}");
        let lam_max = sol_hard.lam_g.iter().map(|l| l.amax()).fold(0.0, f64::max);
        let mut soft = hard.clone();
        soften(&mut soft, 10.0 * lam_max + 1.0);
        // one Clarabel instance for the soft QP and the hard one after it (its pattern changes)
        let mut cb = tight_clarabel();
        let (sc, sol_c) = solve_cold(&soft, &mut cb);
        let mut r = tight_riccati();
        let (sr, sol_r) = solve_cold(&soft, &mut r);
        assert_eq!(
            (sc, sr),
            (QpStatus::Solved, QpStatus::Solved),
            "seed {seed}: {:?}",
            r.info()
        );
        let dc = max_primal_diff(&sol_hard, &sol_c);
        let dr = max_primal_diff(&sol_hard, &sol_r);
        assert!(
            dc < 1e-6 && dr < 1e-6,
            "seed {seed}: clarabel {dc:e}, riccati {dr:e} from hard"
        );
        // the same backends on the hard QP again: nothing of the soft solve is left behind
        let (sc, again_c) = solve_cold(&hard, &mut cb);
        let (sr, again_r) = solve_cold(&hard, &mut r);
        assert_eq!(
            (sc, sr),
            (QpStatus::Solved, QpStatus::Solved),
            "seed {seed}"
        );
        assert!(max_primal_diff(&sol_hard, &again_r) < 1e-6, "seed {seed}");
        assert!(max_primal_diff(&sol_hard, &again_c) < 1e-6, "seed {seed}");
        // and a warm start from the soft solution's multipliers
        let mut w = RiccatiBackend::new(RiccatiSettings {
            warm_start: true,
            warm_start_max_iter: 50,
            ..tight_riccati_settings()
        })
        .unwrap();
        let mut buf = sol_r.clone();
        assert!(w.solve(&soft, &mut buf).is_usable(), "seed {seed}");
        assert!(w.solve(&hard, &mut buf).is_usable(), "seed {seed}");
        assert!(
            max_primal_diff(&sol_hard, &buf) < 1e-5,
            "seed {seed}: warm after soft"
        );
    }
}

/// Rows that cannot all hold: at every knot, row 0 asked to be 0.5 above its old upper bound and row 1
/// 2 m above it (lower bounds only), and at knot 3 row 0 also given crossed bounds (both sides soft,
/// both violated). Hard, both backends find the QP
/// infeasible; soft, both solve it to the same point, whose violation falls as the penalty rises.
#[test]
fn unsatisfiable_soft_rows_are_solved_alike_by_both_backends() {
    for seed in 0..4 {
        let mut qp = synthetic_qp(&SyntheticSpec::reference(20), 950 + seed);
        for k in 1..=qp.dims.n {
            // row 0 >= its upper bound + 0.5; row 1 pushed 2 m out
            qp.g_lb[k][0] = qp.g_ub[k][0] + 0.5;
            qp.g_ub[k][0] = f64::INFINITY;
            qp.g_lb[k][1] = qp.g_ub[k][1] + 2.0;
            qp.g_ub[k][1] = f64::INFINITY;
        }
        qp.g_ub[3][0] = qp.g_lb[3][0] - 0.3;
        let (sc, _) = solve_cold(&qp, &mut tight_clarabel());
        let (sr, _) = solve_cold(&qp, &mut tight_riccati());
        assert_eq!(
            (sc.class(), sr.class()),
            ("infeasible", "infeasible"),
            "seed {seed}: hard {sc:?} / {sr:?}"
        );
        let mut last_violation = f64::INFINITY;
        for rho in [1.0, 10.0, 100.0] {
            soften(&mut qp, rho);
            let (sc, sol_c) = solve_cold(&qp, &mut tight_clarabel());
            let mut r = tight_riccati();
            let (sr, sol_r) = solve_cold(&qp, &mut r);
            assert!(
                sc.is_usable() && sr.is_usable(),
                "seed {seed}, rho {rho}: {sc:?} / {sr:?} {:?}",
                r.info()
            );
            let (vc, vr) = (total_violation(&qp, &sol_c), total_violation(&qp, &sol_r));
            let oc = qp.objective(&sol_c) + rho * vc;
            let or = qp.objective(&sol_r) + rho * vr;
            // the same optimum (the violation can be flat along some rows, so compare the objective)
            assert!(
                (oc - or).abs() <= 1e-7 * (1.0 + oc.abs()),
                "seed {seed}, rho {rho}: objectives {oc} / {or}"
            );
            assert!(vr > 0.0, "the rows cannot all hold");
            assert!(
                vr <= last_violation + 1e-9,
                "seed {seed}, rho {rho}: violation {vr} rose"
            );
            last_violation = vr;
        }
    }
}

/// A dump written before soft rows (no `g_penalty`) loads with every row hard.
#[test]
fn dumps_without_penalties_load_as_hard_rows() {
    use wbmpc_core::qp::dump::QpDump;
    let mut qp = synthetic_qp(&SyntheticSpec::reference(4), 7);
    soften(&mut qp, 5.0);
    let text = QpDump::new("soft", qp.clone()).to_json();
    let back = QpDump::from_json(&text).unwrap();
    assert_eq!(back.qp.g_penalty[2][1], 5.0);
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["qp"].as_object_mut().unwrap().remove("g_penalty");
    let old = QpDump::from_json(&v.to_string()).unwrap();
    assert!(old.qp.g_penalty.iter().all(|p| p.iter().all(|&x| x == 0.0)));
}
