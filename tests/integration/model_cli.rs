//! `wbmpc model`: the JSON a user checks a robot file with.
use crate::common::wbmpc;

/// `wbmpc model --json ARGS`, asserted to succeed, parsed.
fn model_json<S: AsRef<std::ffi::OsStr>>(args: impl IntoIterator<Item = S>) -> serde_json::Value {
    let out = wbmpc()
        .args(["model", "--json"])
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn model_json_has_the_documented_keys() {
    let v = model_json(["--robot", "panda-diffdrive"]);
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

/// A gripper event in a behaviour for a robot without a gripper is a `check` error naming the robot.
#[test]
fn check_refuses_a_gripper_on_a_robot_without_one() {
    let robot = crate::common::edited_robot("xarm6-diffdrive", "nogripper", |text| {
        let (start, end) = (
            text.find("[gripper]").unwrap(),
            text.find("[limits]").unwrap(),
        );
        format!("{}{}", &text[..start], &text[end..])
            .replace("name = \"xarm6-diffdrive\"", "name = \"xarm6-nogripper\"")
    });
    let dir = robot.parent().unwrap();
    let script = dir.join("grasp.rhai");
    std::fs::write(
        &script,
        "let b = behaviour(\"grasp\");\nb.stage(\"s\", #{ duration: 1.0, tasks: [ee_pose(hold())],\n    on_end: close_gripper() });\nb\n",
    )
    .unwrap();
    let out = wbmpc()
        .args(["check", "--robot"])
        .arg(&robot)
        .arg(&script)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("{}:3:13: close_gripper(): robot 'xarm6-nogripper' has no gripper (its robot file has no [gripper] section)", script.display())),
        "{err}"
    );
}

/// A behaviour written for one robot says why when checked on another.
#[test]
fn check_says_why_a_panda_behaviour_does_not_fit_the_xarm() {
    let out = wbmpc()
        .args([
            "check",
            "--robot",
            "xarm6-diffdrive",
            "behaviours/door.rhai",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("behaviours/door.rhai:")
            && err.contains("this behaviour is written for robot panda-diffdrive (its standing points, block pose and posture weights were tuned on the Panda); this run's robot is 'xarm6-diffdrive'"),
        "{err}"
    );
}

/// `wbmpc model --check FILE`: what a loadable file leaves to defaults or gets wrong, and the effective limits;
/// a file that breaks a rule exits 2 naming the file and the field.
#[test]
fn model_check_lists_what_is_missing_or_suspicious() {
    let mut text = String::new();
    let file = crate::common::edited_robot("xarm6-diffdrive", "model-check", |t| {
        let cut = t.find("# Collision shapes").unwrap();
        text = t[..cut].replace("ready_pose = [0.0, -0.6, -0.8, 0.0, 1.4, 0.0]\n", "");
        text.clone()
    });
    let v = model_json([std::ffi::OsStr::new("--check"), file.as_os_str()]);
    let fields: Vec<&str> = v["findings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["field"].as_str().unwrap())
        .collect();
    assert_eq!(
        fields,
        [
            "ready_pose",
            "collision_spheres",
            "sim.arm_kp",
            "sim.caster_links",
            "link 'link2' <inertia>",
            "link 'link3' <inertia>"
        ]
    );
    let j3 = &v["joints"][2];
    assert_eq!(j3["upper_rad"], 0.19198);
    assert!((j3["effective"]["upper_rad"].as_f64().unwrap() - 0.14198).abs() < 1e-12);
    // breaking a rule: exit 2, file and field named
    std::fs::write(
        &file,
        text.replace("wheel_radius_m = 0.1", "wheel_radius_m = 0.2"),
    )
    .unwrap();
    let out = wbmpc()
        .args(["model", "--check"])
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "failed to load robot '{}': [base] wheel_radius_m = 0.2 but wheel 'left_wheel_joint'",
            file.display()
        )),
        "{err}"
    );
}

/// `ee()` and `base()` in scripts are the robot file's EE frame (its offset included) and base frame at the start,
/// on every shipped robot; `posture("ready")` is its ready pose.
#[test]
fn scripts_get_the_robot_files_ee_base_and_ready_pose() {
    let dir = std::env::temp_dir().join(format!("wbmpc-ee-base-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for robot in crate::common::robot_files() {
        let model = wbmpc_core::model::RobotModel::load(&robot).unwrap();
        let o = model.link_from_ee().translation.vector;
        let ready: Vec<String> = model
            .ready_pose()
            .iter()
            .map(|v| format!("{v:?}"))
            .collect();
        let script = dir.join("roles.rhai");
        std::fs::write(
            &script,
            format!(
                r#"let want = frame("{ee}") * vec3({x:?}, {y:?}, {z:?});
if (ee().position - want).norm() > 1e-12 {{ throw "ee() is not the EE frame"; }}
if (base().position - frame("{base}").position).norm() > 1e-12 {{ throw "base() is not the base frame"; }}
let q = ready_pose();
let r = [{ready}];
for i in 0..r.len() {{ if q[i] != r[i] {{ throw "ready_pose() is not the robot file's"; }} }}
let b = behaviour("roles");
b.stage("s", #{{ duration: 1.0, tasks: [ee_pose(hold(ee())), posture("ready")] }});
b
"#,
                ee = model.ee_link(),
                base = model.base_link(),
                x = o.x,
                y = o.y,
                z = o.z,
                ready = ready.join(", ")
            ),
        )
        .unwrap();
        let out = wbmpc()
            .args(["check", "--robot"])
            .arg(&robot)
            .arg(&script)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}: {}",
            robot.display(),
            crate::common::output_text(&out)
        );
    }
}

/// A robot file of an earlier version (floor circles) is refused with what to write instead, and
/// `--collision` still proposes shapes for it from its URDF.
#[test]
fn old_collision_circles_are_refused_with_what_to_write() {
    let file = crate::common::edited_robot("panda-diffdrive", "old-circles", |t| {
        format!("{t}\n[[collision_circles]]\nlink = \"base_link\"\noffset_m = [0.0, 0.0, 0.0]\nradius_m = 0.3\n")
    });
    let out = wbmpc()
        .args(["model", "--robot"])
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("[[collision_spheres]]")
            && err.contains("wbmpc model --robot FILE --collision"),
        "{err}"
    );
    let out = wbmpc()
        .args(["model", "--collision", "--robot"])
        .arg(&file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("link = \"panda_link4\"") && text.contains("[[collision_capsules]]"),
        "{text}"
    );
}

/// `wbmpc model --self-pairs N`: every checked link pair with its smallest sampled distance, and as
/// TOML the robot file's allowed pairs plus those that never came within the margin. A pair that sits
/// close at the ready pose cannot be reported farther than it is there, and a robot file with the
/// proposed pairs allowed loads and checks none of them any more.
#[test]
fn self_pairs_lists_sampled_distances_and_the_pairs_never_in_collision() {
    let out = wbmpc()
        .args([
            "model",
            "--robot",
            "panda-diffdrive",
            "--self-pairs",
            "3000",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // the ready pose: links 2 and 4 are 15 mm apart (`wbmpc model` prints the self clearance)
    let row = text
        .lines()
        .find(|l| l.contains("panda_link2") && l.contains("panda_link4"))
        .unwrap_or_else(|| panic!("no link2/link4 row: {text}"));
    let d: f64 = row.split_whitespace().last().unwrap().parse().unwrap();
    assert!(d <= 0.0154, "link2/link4 {d} m, 0.015 m at the ready pose");
    let line = text
        .lines()
        .find(|l| l.starts_with("allowed_pairs = "))
        .unwrap_or_else(|| panic!("no allowed_pairs line: {text}"));
    let v: toml::Value = toml::from_str(line).unwrap();
    let pairs = v["allowed_pairs"].as_array().unwrap();
    assert_eq!(
        pairs[0].as_array().unwrap()[0].as_str(),
        Some("panda_link5")
    );
    assert!(pairs.len() > 1, "{text}");
    // the robot file with these pairs allowed: none of them is checked any more, link2/link4 still is
    let dir = std::env::temp_dir().join(format!("wbmpc-self-pairs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let robots = crate::common::root().join("sim/robots");
    let shipped = std::fs::read_to_string(robots.join("panda-diffdrive.toml")).unwrap();
    let mut file: toml::Table = toml::from_str(&shipped).unwrap();
    let urdf = file["urdf"].as_str().unwrap().to_string();
    file.insert(
        "urdf".into(),
        robots.join(urdf).to_str().unwrap().to_string().into(),
    );
    file["collision"]
        .as_table_mut()
        .unwrap()
        .insert("allowed_pairs".into(), v["allowed_pairs"].clone());
    let path = dir.join("panda-allowed.toml");
    std::fs::write(&path, toml::to_string(&file).unwrap()).unwrap();
    let out = wbmpc()
        .args(["model", "--self-pairs", "3000", "--robot"])
        .arg(&path)
        .output()
        .unwrap();
    let again = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{again}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for p in pairs {
        let p = p.as_array().unwrap();
        let (a, b) = (p[0].as_str().unwrap(), p[1].as_str().unwrap());
        assert!(
            !again
                .lines()
                .any(|l| l.starts_with("  ") && l.contains(a) && l.contains(b)),
            "{a}/{b} is still checked: {again}"
        );
    }
    assert!(again.contains("panda_link4"), "{again}");
}
