//! `wbmpc run` against the real simulator: the robot reaches a target and comes back in pybullet.
use crate::common::wbmpc;

#[test]
fn reach_and_back_in_pybullet_within_two_centimetres() {
    let dir = std::env::temp_dir().join(format!("wbmpc-pb-reach-{}", std::process::id()));
    let out = wbmpc()
        .args([
            "run",
            "reach",
            "--sim",
            "pybullet",
            "--world",
            "empty",
            "--target",
            "1.0,0.4,0.8",
            "--and-back",
            "--reach-s",
            "6",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["sim"], "pybullet");
    assert_eq!(m["success"], true, "{text}");
    let err = m["ee_position_error_m"]["final"].as_f64().unwrap();
    assert!(err <= 0.02, "final EE error {err} m in pybullet");
    assert_eq!(m["stages"].as_array().unwrap().len(), 2, "reach, then back");
    assert!(m["joint_limit_violation_max"].as_f64().unwrap() < 1e-3);
}
