//! The behaviour language end to end through `wbmpc run`: a pick-and-place whose stages end on
//! `ee_error_below` and the gripper conditions alone, with a carry that moves with the base; and the
//! gripper conditions meaning the same in both simulators (the fingers take their time, `grasped()`
//! is an object held, `released()` waits for the fingers to open).
use crate::common::{output_text, root, run_metrics, wbmpc};
use std::path::PathBuf;

fn temp(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("wbmpc-lang-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn stage<'a>(m: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    m["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("no stage '{name}' in {}", m["stages"]))
}

fn duration(m: &serde_json::Value, name: &str) -> f64 {
    stage(m, name)["duration_s"].as_f64().unwrap()
}

/// `behaviours/pick_and_place.rhai` on the kinematic simulator: every stage ends on its condition
/// (none times out), each moving stage's EE ends within its tolerance of its point, the gripper
/// stages last the fingers' travel time (0.2 s for the Panda), and the carry keeps the EE where it
/// was on the base while the base drives 1 m.
#[test]
fn a_pick_and_place_ending_on_its_conditions_passes_through_every_point() {
    let dir = temp("pick");
    let file = root().join("behaviours/pick_and_place.rhai");
    let (m, text) = run_metrics(
        [
            file.to_str().unwrap(),
            "--sim",
            "kinematic",
            "--world",
            "empty",
            "--max-duration-s",
            "90",
            "--no-record",
        ],
        &dir,
    );
    assert_eq!(m["success"], true, "{text}");
    assert_eq!(m["end_reason"], "finished", "{text}");
    let names: Vec<&str> = m["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "above_pick",
            "descend",
            "grip",
            "lift",
            "carry",
            "over_place",
            "place",
            "let_go",
            "back_off"
        ]
    );
    for (name, tolerance) in [
        ("above_pick", 0.01),
        ("descend", 0.01),
        ("lift", 0.01),
        ("over_place", 0.01),
        ("place", 0.01),
        ("back_off", 0.01),
    ] {
        let e = stage(&m, name)["ee_position_error_m"]["final"]
            .as_f64()
            .unwrap();
        // the metric is against the knot-0 reference the tick after the condition held
        assert!(
            e < tolerance + 0.002,
            "{name}: final EE error {e} m\n{text}"
        );
    }
    // the lines take 3, 1.5, 1.5, 2, 1.5, 1.5 s: a stage that ended before its line would not be there
    for (name, line_s) in [("above_pick", 3.0), ("descend", 1.5), ("place", 1.5)] {
        assert!(duration(&m, name) >= line_s, "{name}: {}", stage(&m, name));
    }
    for name in ["grip", "let_go"] {
        let d = duration(&m, name);
        assert!(
            (0.19..0.35).contains(&d),
            "{name} lasted {d} s: the fingers take 0.2 s"
        );
    }
    // the carry's EE reference is the EE relative to the base: it follows the base's 1 m drive
    let carry = &stage(&m, "carry")["ee_position_error_m"];
    assert!(
        carry["max"].as_f64().unwrap() < 0.02,
        "carry: EE from its base-relative reference {carry}"
    );
    assert!(duration(&m, "carry") >= 5.0, "{}", stage(&m, "carry"));
}

/// Grasp the door handle and let go, in both simulators: `grasped()` holds once the fingers have
/// closed on the handle, `released()` only once they have opened again (not the tick the open
/// command goes out).
fn grasp_and_release(sim: &str) {
    let dir = temp(&format!("grasp-{sim}"));
    let file = dir.join("grasp_handle.rhai");
    std::fs::write(
        &file,
        r#"// grasp the door handle and let go again: each gripper stage ends when the fingers are done
let handle = frame("door/handle");
let b = behaviour("grasp_handle");
b.stage("reach", #{ tasks: [ee_pose(line_to(approach(handle, 0.1), 4.0).line_to(handle, 2.0)).weight(20),
                            posture("ready").named("joint_centre").weight(0.02)],
    end_when: ee_error_below(0.008), timeout: 20, on_end: close_gripper() });
b.stage("grip", #{ tasks: [ee_pose(hold(handle)).weight(20), wheel_velocity(0).weight(10)],
    end_when: all([grasped(), gripper_closed()]), timeout: 3 });
b.stage("let_go", #{ tasks: [ee_pose(hold(handle)).weight(20), wheel_velocity(0).weight(10)],
    on_start: open_gripper(), end_when: released(), timeout: 3 });
b
"#,
    )
    .unwrap();
    // the door world judges a run by the door's traversal (exit 1 here): only the stages count
    let out = crate::common::wbmpc()
        .args([
            "run",
            file.to_str().unwrap(),
            "--sim",
            sim,
            "--world",
            "door",
        ])
        .args(["--max-duration-s", "40", "--no-record", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let text = crate::common::output_text(&out);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["end_reason"], "finished", "{sim}: {text}");
    assert!(!text.contains("timed out"), "{sim}: {text}");
    let (grip, let_go) = (duration(&m, "grip"), duration(&m, "let_go"));
    eprintln!("{sim}: grip {grip:.2} s, let_go {let_go:.2} s");
    // not the tick the command goes out: in pybullet the fingers stop on the 2.4 cm bar after
    // 0.05 s and open again in 0.14 s; the kinematic fingers take their full 0.2 s both ways
    assert!(
        grip >= 0.04,
        "{sim}: grasped after {grip} s: the fingers take time"
    );
    assert!(let_go >= 0.1, "{sim}: released after {let_go} s: at once");
}

#[test]
fn grasped_and_released_wait_for_the_fingers_in_the_kinematic_simulator() {
    grasp_and_release("kinematic");
}

#[test]
fn grasped_and_released_wait_for_the_fingers_in_pybullet() {
    grasp_and_release("pybullet");
}

/// With nothing to hold, closing the gripper grasps nothing: `grasped()` never holds in the empty
/// world, while `gripper_closed()` does once the fingers are shut.
#[test]
fn closing_on_nothing_is_not_a_grasp() {
    let dir = temp("nothing");
    let file = dir.join("close_on_nothing.rhai");
    std::fs::write(
        &file,
        r#"let b = behaviour("close_on_nothing");
b.stage("close", #{ tasks: [ee_pose(hold())], on_start: close_gripper(), end_when: gripper_closed(), timeout: 2 });
b.stage("grasp", #{ tasks: [ee_pose(hold())], end_when: grasped(), timeout: 1, on_timeout: "next" });
b.stage("after", #{ duration: 0.2, tasks: [ee_pose(hold())] });
b
"#,
    )
    .unwrap();
    let (m, text) = run_metrics(
        [file.to_str().unwrap(), "--sim", "kinematic", "--no-record"],
        &dir,
    );
    let close = duration(&m, "close");
    assert!((0.19..0.35).contains(&close), "close: {close} s\n{text}");
    assert!(
        duration(&m, "grasp") >= 1.0,
        "grasped() held with nothing in the gripper\n{text}"
    );
    assert!(m["diagnostics"].to_string().contains("timed out"), "{text}");
}

/// A stage that times out with `on_timeout: "abort"` ends the run as a failure: exit code 1,
/// `success: false`, `end_reason: "aborted"` and the timeout in the diagnostics (the shipped
/// reach_over_table uses this, so that a reach that never gets there is not reported as success).
#[test]
fn an_aborting_timeout_fails_the_run_and_says_why() {
    let dir = temp("abort");
    let file = dir.join("unreachable.rhai");
    std::fs::write(
        &file,
        r#"let far = pose(vec3(9.0, 0.0, 0.8), ee().rotation);
let b = behaviour("unreachable");
b.stage("reach", #{ tasks: [ee_pose(far)], end_when: ee_error_below(0.001), timeout: 0.5, on_timeout: "abort" });
b.stage("never", #{ duration: 1.0, tasks: [ee_pose(hold())] });
b
"#,
    )
    .unwrap();
    let out = wbmpc()
        .args([
            "run",
            file.to_str().unwrap(),
            "--sim",
            "kinematic",
            "--no-record",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let text = output_text(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["success"], false, "{text}");
    assert_eq!(m["end_reason"], "aborted", "{text}");
    // ... with how far the EE is and what holds it (here nothing: 9 m is out of reach in 0.5 s)
    let diagnostics = m["diagnostics"].to_string();
    assert!(
        diagnostics.contains("stage 'reach' timed out, the EE "),
        "{text}"
    );
    assert!(diagnostics.contains("cm from its reference: "), "{text}");
    assert!(
        diagnostics.contains("no collision margin or joint limit"),
        "{text}"
    );
    assert!(text.contains("end: aborted"), "{text}");
}
