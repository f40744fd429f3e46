//! QP dump and replay: JSON round trip (infinite and NaN numbers included), replay, malformed files.
use wbmpc_core::qp::dump::{replay, synthetic_qp, QpDump, QpDumpError, SyntheticSpec};
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, OcpQp, OcpQpSolution, QpBackend, QpStatus,
};

fn same_qp(a: &OcpQp, b: &OcpQp) {
    assert_eq!(a.dims, b.dims);
    let eq = |x: &[f64], y: &[f64]| {
        x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())
    };
    macro_rules! cmp {
        ($($f:ident),*) => {$(
            assert_eq!(a.$f.len(), b.$f.len());
            for (k, (p, q)) in a.$f.iter().zip(&b.$f).enumerate() {
                assert_eq!(p.shape(), q.shape(), "{} at knot {k}", stringify!($f));
                assert!(eq(p.as_slice(), q.as_slice()), "{} at knot {k} differs", stringify!($f));
            }
        )*};
    }
    cmp!(
        q_mat, s_mat, r_mat, q_vec, r_vec, a, b, c, x_lb, x_ub, u_lb, u_ub, c_mat, d_mat, g_lb,
        g_ub
    );
    assert!(eq(a.x0.as_slice(), b.x0.as_slice()));
}

#[test]
fn dump_round_trips_bit_exactly_with_infinities_and_nan() {
    let mut qp = synthetic_qp(&SyntheticSpec::reference(6), 11);
    qp.q_vec[2][1] = f64::NAN;
    qp.q_vec[3][0] = 1.0 / 3.0;
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    sol.x[1][2] = -0.125;
    sol.iterations = 7;
    let dump = QpDump::new("tick 42", qp.clone()).with_result(
        "clarabel",
        QpStatus::NumericalError,
        Some(sol),
    );
    let text = dump.to_json();
    assert!(text.contains("\"-inf\"") && text.contains("\"nan\""));
    let back = QpDump::from_json(&text).unwrap();
    same_qp(&qp, &back.qp);
    assert_eq!(back.label, "tick 42");
    assert_eq!(back.backend.as_deref(), Some("clarabel"));
    assert_eq!(back.status, Some(QpStatus::NumericalError));
    let s = back.solution.unwrap();
    assert_eq!(s.x[1][2], -0.125);
    assert_eq!(s.iterations, 7);
}

#[test]
fn replay_of_a_saved_dump_reproduces_the_solution() {
    let qp = synthetic_qp(&SyntheticSpec::reference(20), 12);
    let mut clarabel = ClarabelBackend::new(ClarabelSettings::default()).unwrap();
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    let status = clarabel.solve(&qp, &mut sol);
    assert_eq!(status, QpStatus::Solved);
    let dir = std::env::temp_dir().join(format!("wbmpc-qp-dump-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tick.json");
    QpDump::new("synthetic 12", qp)
        .with_result(clarabel.name(), status, Some(sol))
        .save(&path)
        .unwrap();

    let dump = QpDump::load(&path).unwrap();
    let mut fresh = ClarabelBackend::new(ClarabelSettings::default()).unwrap();
    let r = replay(&dump, &mut fresh);
    assert_eq!(r.status, QpStatus::Solved);
    assert_eq!(r.same_status_class, Some(true));
    assert!(
        r.max_primal_diff.unwrap() < 1e-9,
        "replay differs by {:?}",
        r.max_primal_diff
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn malformed_dumps_are_errors_naming_the_problem() {
    let qp = synthetic_qp(&SyntheticSpec::reference(3), 13);
    let good = QpDump::new("", qp).to_json();

    let wrong_format = good.replacen("wbmpc-ocp-qp", "something-else", 1);
    let e = QpDump::from_json(&wrong_format).unwrap_err().to_string();
    assert_eq!(
        e,
        "qp dump is malformed: format is 'something-else', expected 'wbmpc-ocp-qp'"
    );

    let bad_word = good.replacen("\"inf\"", "\"infinity\"", 1);
    let e = QpDump::from_json(&bad_word).unwrap_err().to_string();
    assert!(e.contains("'infinity' is not a number"), "{e}");

    // three knots of dims, but a state Hessian missing
    let v: serde_json::Value = serde_json::from_str(&good).unwrap();
    let mut v2 = v.clone();
    v2["qp"]["q_mat"].as_array_mut().unwrap().pop();
    let e = QpDump::from_json(&v2.to_string()).unwrap_err().to_string();
    assert_eq!(
        e,
        "qp dump is malformed: qp field 'q_mat' has 3 knots, expected 4"
    );

    let path = std::env::temp_dir().join("wbmpc-no-such-dump.json");
    match QpDump::load(&path) {
        Err(QpDumpError::Io { path: p, .. }) => assert_eq!(p, path),
        other => panic!("expected an io error, got {other:?}"),
    }
}
