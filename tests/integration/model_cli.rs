//! `wbmpc model`: the JSON a user checks a robot file with.
use crate::common::wbmpc;

#[test]
fn model_json_has_the_documented_keys() {
    let out = wbmpc()
        .args(["model", "--robot", "panda-diffdrive", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "robot",
        "urdf",
        "base_link",
        "ee_link",
        "arm_joints",
        "state",
        "world_from_base",
        "world_from_ee",
        "jacobian",
        "manipulability",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(v["robot"], "panda-diffdrive");
    assert!(v["urdf"]
        .as_str()
        .unwrap()
        .ends_with("sim/robots/panda_diffdrive.urdf"));
    assert_eq!(v["arm_joints"].as_array().unwrap().len(), 7);
    let jac = v["jacobian"].as_array().unwrap();
    assert_eq!(jac.len(), 6);
    assert!(jac.iter().all(|r| r.as_array().unwrap().len() == 10));
    assert_eq!(
        v["world_from_ee"]["quaternion_xyzw"]
            .as_array()
            .unwrap()
            .len(),
        4
    );
    let m = v["manipulability"].as_f64().unwrap();
    assert!((m - 0.0805).abs() < 1e-3, "ready-pose manipulability {m}");
}

#[test]
fn model_rejects_bad_input_with_one_line() {
    let out = wbmpc()
        .args(["model", "--robot", "no-such-robot"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.starts_with("error: failed to load robot")
            && err.contains("no robot named 'no-such-robot'"),
        "{err}"
    );
    let out = wbmpc()
        .args(["model", "--state", "0,0,0,1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr)
        .contains("--state has 4 values but robot 'panda-diffdrive' has 10"));
    let out = wbmpc()
        .args(["model", "--state", "0,0,0,0,-0.78,0,0.5,0,1.57,0.78"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr)
        .contains("joint 'panda_joint4' = 0.5 rad is outside its limits"));
}

/// `wbmpc doc | head -1`: a reader that closes stdout early ends the command quietly (exit 0, no panic
/// message), as for any Unix filter. The read end is closed before the command starts writing (its
/// output fits in a pipe buffer, so a reader that read one line first would not close it in time).
#[test]
fn a_closed_stdout_ends_the_output_quietly() {
    use std::process::Stdio;
    let mut child = wbmpc()
        .arg("doc")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
}
