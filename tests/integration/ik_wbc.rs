//! The IK-based WBC baseline (`--controller ik-wbc`) in closed loop on the kinematic simulator: it reaches
//! the paper's EE target from the paper's start points without touching a joint limit, keeps its
//! collision circles off the obstacles, and refuses bad weights and states by name.
use crate::common::{panda, wbmpc};
use nalgebra::DVector;
use wbmpc_core::collision::Obstacles;
use wbmpc_core::ik_wbc::{IkWbcController, IkWbcSettings};
use wbmpc_core::ocp::{HorizonParams, OrientationError, TaskId, TaskKind, TaskReference, TaskSpec};
use wbmpc_core::solver::ControlMode;
use wbmpc_runtime::Controller;

fn run_reach(tag: &str, extra: &[&str]) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("wbmpc-ikwbc-{}-{tag}", std::process::id()));
    let out = wbmpc()
        .args([
            "run",
            "reach",
            "--sim",
            "kinematic",
            "--controller",
            "ik-wbc",
            "--no-record",
        ])
        .args(extra)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let m: serde_json::Value = std::fs::read_to_string(dir.join("metrics.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or_else(|| {
            panic!(
                "{tag}: no metrics.json: {}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            )
        });
    let _ = std::fs::remove_dir_all(&dir);
    m
}

/// Table I / Fig. 4 set-up: EE target at the origin (0.6 m high), base starts (-2, 0), (1, -2), (4, 0), heading 0.
#[test]
fn ik_wbc_reaches_the_origin_from_the_papers_start_points_within_joint_limits() {
    for start in ["-2,0,0", "1,-2,0", "4,0,0"] {
        let m = run_reach(
            &start.replace(',', "_"),
            &[
                "--target",
                "0,0,0.6",
                "--reach-s",
                "20",
                &format!("--start={start}"),
            ],
        );
        assert_eq!(m["controller"], "ik-wbc");
        assert_eq!(m["success"], true, "start {start}: {m}");
        let err = m["ee_position_error_m"]["final"].as_f64().unwrap();
        assert!(err < 0.001, "start {start}: final EE error {err} m");
        assert_eq!(
            m["joint_limit_violation_max"].as_f64().unwrap(),
            0.0,
            "start {start}"
        );
        assert_eq!(m["solver_failures"].as_u64().unwrap(), 0, "start {start}");
        let manip = &m["manipulability"];
        for k in ["min", "mean", "final"] {
            assert!(
                manip[k].as_f64().unwrap() > 0.0,
                "start {start}: manipulability {manip}"
            );
        }
    }
}

/// A target behind the pillar of the obstacles world: the myopic baseline stalls in front of it (that is
/// the paper's point), but its collision dampers keep every circle clear of the obstacles.
#[test]
fn ik_wbc_collision_dampers_keep_the_circles_off_the_obstacles() {
    let m = run_reach(
        "obstacles",
        &[
            "--world",
            "obstacles",
            "--target",
            "3.3,-0.1,0.9",
            "--reach-s",
            "10",
        ],
    );
    let clearance = m["collision_clearance_min_m"].as_f64().unwrap();
    assert!(
        clearance >= 0.0,
        "a circle touched an obstacle: clearance {clearance} m"
    );
    assert!(
        clearance < 0.1,
        "the base never came near the pillar ({clearance} m)"
    );
    assert_eq!(m["solver_failures"].as_u64().unwrap(), 0);
    assert_eq!(m["joint_limit_violation_max"].as_f64().unwrap(), 0.0);
}

#[test]
fn ik_wbc_refuses_bad_weights_and_states_naming_them() {
    let model = panda();
    let tasks = vec![
        TaskSpec {
            name: "ee_pose".into(),
            kind: TaskKind::EePose {
                orientation: OrientationError::Trace,
            },
            q_diag: vec![10.0; 4],
        },
        TaskSpec {
            name: "base".into(),
            kind: TaskKind::BasePosition,
            q_diag: vec![1.0; 2],
        },
    ];
    let mut ctl: Box<dyn Controller> = Box::new(
        IkWbcController::new(
            model.clone(),
            tasks.clone(),
            IkWbcSettings::for_robot(&model),
        )
        .unwrap(),
    );
    assert_eq!(ctl.name(), "ik-wbc");
    assert!(ctl.predicted().is_none(), "the baseline has no horizon");
    let ready = DVector::from_column_slice(model.ready_pose());
    let mut params = HorizonParams::new(&tasks, 21, |t| {
        wbmpc_core::ocp::tasks::placeholder_reference(&t.kind, 7, 2, &ready)
    });
    let x = model.default_state();
    params.refs[0][0] = TaskReference::Pose(model.world_from_ee(x.as_slice()));
    params.weights.fill_row(TaskId(0), 1.0);
    params.weights.set(TaskId(1), 12, -0.5);
    let r = ctl.feedback(&x, &params, &Obstacles::default());
    assert_eq!(r.mode, ControlMode::Holding);
    assert_eq!(
        r.fault.as_deref(),
        Some("weight of task 'base' at knot 12 is -0.5: weights must be finite and >= 0")
    );
    params.weights.set(TaskId(1), 12, f64::NAN);
    let r = ctl.feedback(&x, &params, &Obstacles::default());
    assert_eq!(
        r.fault.as_deref(),
        Some("weight of task 'base' at knot 12 is NaN: weights must be finite and >= 0")
    );
    params.weights.set(TaskId(1), 12, 0.0);
    let mut bad_x = x.clone();
    bad_x[6] = f64::NAN;
    let r = ctl.feedback(&bad_x, &params, &Obstacles::default());
    assert_eq!(
        r.fault.as_deref(),
        Some("measured state entry 6 (panda_joint4) is NaN: not finite")
    );
    let r = ctl.feedback(&x, &params, &Obstacles::default());
    assert_eq!((r.mode, r.fault), (ControlMode::Tracking, None));
    // holding still at the start pose: the command is (close to) zero
    assert!(ctl.command().0.amax() < 1e-3, "{}", ctl.command().0);
}

/// `--ik-gain` sets the baseline's task gain k: a higher gain closes the same step faster (the EE error
/// after 2 s is smaller); a negative gain, or the flag on the MPC, is refused with one message.
#[test]
fn ik_gain_sets_the_task_gain_and_bad_uses_are_refused() {
    let short = ["--target", "0.8,0.3,0.7", "--max-duration-s", "2"];
    let slow = run_reach("gain05", &[&short[..], &["--ik-gain", "0.5"]].concat());
    let fast = run_reach("gain2", &[&short[..], &["--ik-gain", "2"]].concat());
    let (es, ef) = (
        slow["ee_position_error_m"]["final"].as_f64().unwrap(),
        fast["ee_position_error_m"]["final"].as_f64().unwrap(),
    );
    assert!(ef < 0.7 * es, "k = 2: {ef} m after 2 s, k = 0.5: {es} m");
    for (args, want) in [
        (
            vec!["--controller", "ik-wbc", "--ik-gain", "-1"],
            "--ik-gain -1",
        ),
        (vec!["--controller", "wbmpc", "--ik-gain", "1"], "--ik-gain"),
    ] {
        let out = wbmpc()
            .args(["run", "reach", "--no-record", "--max-duration-s", "0.1"])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} ran");
        assert!(
            err.contains(want) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
}
