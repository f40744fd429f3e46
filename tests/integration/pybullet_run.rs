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

/// `behaviours/reach.rhai` on every robot file in sim/robots/, in pybullet: the final EE error within 5 mm.
#[test]
fn reach_behaviour_within_5_mm_in_pybullet_for_every_robot_file() {
    for robot in crate::common::robot_files() {
        let name = robot.file_stem().unwrap().to_string_lossy().into_owned();
        let dir =
            std::env::temp_dir().join(format!("wbmpc-pb-reach-{name}-{}", std::process::id()));
        let robot = robot.display().to_string();
        let (m, text) = crate::common::run_metrics(
            [
                "behaviours/reach.rhai",
                "--sim",
                "pybullet",
                "--world",
                "empty",
                "--no-record",
                "--robot",
                &robot,
            ],
            &dir,
        );
        assert_eq!(m["success"], true, "{name}: {text}");
        let err = m["ee_position_error_m"]["final"].as_f64().unwrap();
        eprintln!("{name}: reach.rhai final EE error {err:.4} m in pybullet");
        assert!(err <= 0.005, "{name}: final EE error {err} m in pybullet");
        assert!(
            m["joint_limit_violation_max"].as_f64().unwrap() < 1e-3,
            "{name}"
        );
    }
}

/// The omni base reaches a target straight to its side, keeping its heading, in pybullet.
#[test]
fn omni_base_reaches_a_sideways_target_in_pybullet() {
    let dir = std::env::temp_dir().join(format!("wbmpc-pb-strafe-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let script = dir.join("strafe.rhai");
    std::fs::write(
        &script,
        r#"// strafe: the base slides 0.8 m to its left without turning, the arm in its ready posture.
requires_base("omni", "a diff-drive base cannot slide sideways");
let b = behaviour("strafe");
b.stage("slide", #{ duration: 6.0, tasks: [
    base_position(line_to(base() * vec3(0.0, 0.8, 0.0), 4.0)).weight(50.0),
    base_heading(0.0).weight(50.0), posture("ready").weight(1.0) ] });
b
"#,
    )
    .unwrap();
    let script = script.display().to_string();
    let args = |robot: &'static str| {
        [
            script.clone(),
            "--sim".into(),
            "pybullet".into(),
            "--world".into(),
            "empty".into(),
            "--robot".into(),
            robot.into(),
        ]
    };
    let (m, text) = crate::common::run_metrics(args("panda-omni"), &dir.join("panda-omni"));
    assert_eq!(m["success"], true, "{text}");
    let rec = wbmpc_record::read_mcap(&dir.join("panda-omni/run.mcap")).unwrap();
    let x = &rec.data.ticks.last().unwrap().x;
    eprintln!(
        "omni strafe: final base ({:.4}, {:.4}, {:.4})",
        x[0], x[1], x[2]
    );
    assert!(
        (x[1] - 0.8).abs() < 0.01 && x[0].abs() < 0.01 && x[2].abs() < 0.01,
        "final base ({}, {}, {})",
        x[0],
        x[1],
        x[2]
    );
    // a diff-drive robot is told why not
    let out = wbmpc()
        .arg("run")
        .args(args("panda-diffdrive"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("this behaviour needs an omni base (a diff-drive base cannot slide sideways); robot 'panda-diffdrive' has a diff-drive base"),
        "{err}"
    );
}
