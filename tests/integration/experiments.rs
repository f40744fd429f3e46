//! The paper's experiments in their shortened CI form, asserting the direction of each effect.
use crate::common::wbmpc;

fn experiment(name: &str, sim: &str) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("wbmpc-exp-{name}-{}", std::process::id()));
    let out = wbmpc()
        .args(["experiment", name, "--quick", "--sim", sim, "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        dir.join(name).join("report.md").exists(),
        "{name}: no report.md\n{text}"
    );
    let m: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join(name).join("metrics.json")).unwrap(),
    )
    .unwrap();
    eprintln!("{text}");
    m
}

/// Table I direction: WBMPC keeps higher manipulability than the IK baseline (start (4, 0), kinematic).
#[test]
fn manipulability_wbmpc_at_least_the_baseline() {
    let m = experiment("manipulability", "kinematic");
    let s = &m["starts"][0];
    assert_eq!(s["start"], serde_json::json!([4.0, 0.0]));
    for k in ["min", "mean", "final"] {
        let (a, b) = (
            s["wbmpc"][k].as_f64().unwrap(),
            s["ik_wbc"][k].as_f64().unwrap(),
        );
        assert!(a >= b, "{k}: wbmpc {a} < ik-wbc {b}");
    }
}

/// Fig. 5: the EE holds within 0.05 m under pushes in pybullet.
#[test]
fn disturbance_ee_error_within_five_centimetres() {
    let m = experiment("disturbance", "pybullet");
    let e = m["ee_position_error_max_m"].as_f64().unwrap();
    assert!(e <= 0.05, "max EE error {e} m");
    assert!(m["pushes"].as_array().unwrap().len() >= 2);
    assert!(
        m["base_displacement_max_m"].as_f64().unwrap() > 0.005,
        "the pushes must move the robot"
    );
}
