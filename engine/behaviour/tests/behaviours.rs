//! Every file in behaviours/ compiles and passes the check (what `wbmpc check` runs in CI), and
//! the paper's experiments say what they should.
use crate::common::*;
use nalgebra::Vector2;
use std::sync::Arc;
use wbmpc_behaviour::*;
use wbmpc_core::ocp::{TaskId, TaskReference};

fn behaviour_files() -> Vec<std::path::PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(root().join("behaviours"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "rhai"))
        .collect();
    files.sort();
    files
}

/// The world a behaviour names in its header (`// World: door (...)`), from sim/worlds/.
fn world_of(file: &std::path::Path) -> Arc<dyn FrameSource> {
    let text = std::fs::read_to_string(file).unwrap();
    let name = text
        .lines()
        .take_while(|l| l.starts_with("//"))
        .find_map(|l| {
            l.split_once("World: ").map(|(_, w)| {
                w.split([' ', '(', '.', ','])
                    .next()
                    .unwrap_or("")
                    .to_string()
            })
        });
    match name.as_deref() {
        Some(w) if root().join(format!("sim/worlds/{w}.toml")).is_file() => Arc::new(
            wbmpc_core::world::World::load(root().join(format!("sim/worlds/{w}.toml"))).unwrap(),
        ),
        _ => door_world(),
    }
}

#[test]
fn every_behaviour_compiles_and_checks() {
    let files = behaviour_files();
    assert!(files.len() >= 3, "{files:?}");
    for f in files {
        let mut c = ctx();
        c.world = world_of(&f);
        let report = check_file(&f, &c).unwrap_or_else(|e| panic!("{e}"));
        assert!(report.horizons_checked > 0);
        assert!(!report.stages.is_empty());
        assert_eq!(report.files[0], f);
        let text = report.to_string();
        assert!(
            text.starts_with(&format!("behaviour '{}'", report.behaviour)),
            "{text}"
        );
    }
}

#[test]
fn check_reports_the_dry_run_timeline() {
    let report = check_file(&root().join("behaviours/transition.rhai"), &ctx()).unwrap();
    assert_eq!(report.behaviour, "transition");
    let starts: Vec<(String, f64)> = report
        .stages
        .iter()
        .map(|s| (s.name.clone(), s.start_s))
        .collect();
    assert_eq!(
        starts,
        vec![("ee_priority".into(), 0.0), ("base_priority".into(), 7.0)]
    );
    assert_eq!(report.duration_s, Some(15.0));
    assert_eq!(
        report.stages[0].tasks,
        vec![
            ("ee_pose".to_string(), 1.0),
            ("base_position".to_string(), 1.0),
            ("wheel_velocity".to_string(), 0.05)
        ]
    );
    assert_eq!(report.stages[1].ends, "after 8 s");
    // the files are the behaviour, the stdlib modules it imports and the stdlib manifest
    let names: Vec<String> = report
        .files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        ["transition.rhai", "arm.rhai", "library.toml", "base.rhai"]
    );
    // a condition-ended stage in the dry run: assumed to hold as soon as it may
    let dir = temp_dir("check");
    let p = write(&dir, "c.rhai", "let b = behaviour(\"c\");\nb.stage(\"grasp\", #{ tasks: [ee_pose(hold())], end_when: grasped(), timeout: 9, on_end: close_gripper() });\nb.stage(\"go\", #{ duration: 2, tasks: [ee_pose(hold())] });\nb\n");
    let report = check_file(&p, &ctx()).unwrap();
    assert_eq!(report.stages[0].ends, "when grasped (timeout 9 s)");
    assert_eq!(report.stages[0].on_end, vec![GripperCommand::Close]);
    assert_eq!(report.stages[1].start_s, 0.0);
    assert_eq!(report.duration_s, Some(2.0));
}

#[test]
fn transition_switches_priority_from_the_ee_to_the_base_at_7_s_with_no_manipulability() {
    let plan = Arc::new(
        engine()
            .compile_file(&root().join("behaviours/transition.rhai"))
            .unwrap(),
    );
    let names: Vec<&str> = plan.tasks().iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["ee_pose", "base_position", "wheel_velocity"]);
    assert_eq!(plan.tasks()[0].q_diag, vec![10.0; 6]);
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(21);
    runner.update(&observation(0.0, &robot).view());
    let obs = observation(6.0, &robot);
    runner.update(&obs.view());
    runner.sample(6.0, 0.1, &obs.view(), &mut params).unwrap();
    let ee = params.weights.row(TaskId(0));
    let base = params.weights.row(TaskId(1));
    let wheels = params.weights.row(TaskId(2));
    // knots up to 7.0 s (k <= 10): base 1; after: base 100 (the EE at 1 and the light wheel-speed
    // cost at 0.05 in both stages)
    assert!(ee.iter().all(|&w| w == 1.0), "{ee:?}");
    assert!(
        base[..=10].iter().all(|&w| w == 1.0) && base[11..].iter().all(|&w| w == 100.0),
        "{base:?}"
    );
    assert!(wheels.iter().all(|&w| w == 0.05), "{wheels:?}");
    assert!(params.manipulability_weight.iter().all(|&w| w == 0.0));
    // the base is commanded backward at 0.1 m/s throughout (one line over both stages)
    for k in [0usize, 10, 20] {
        let tau = 6.0 + 0.1 * k as f64;
        match &params.refs[1][k] {
            TaskReference::Position2(p) => {
                assert!((p - Vector2::new(-0.1 * tau, 0.0)).norm() < 1e-12)
            }
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn hold_under_push_holds_the_start_pose_with_no_base_reference() {
    let plan = Arc::new(
        engine()
            .compile_file(&root().join("behaviours/hold_under_push.rhai"))
            .unwrap(),
    );
    assert_eq!(plan.tasks().len(), 1, "only the EE task: no base reference");
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(21);
    let mut obs = observation(0.0, &robot);
    runner.update(&obs.view());
    // pushed: the EE moved 3 cm; the reference stays the pose measured at the start
    obs.t = 3.0;
    obs.world_from_ee.translation.vector.y += 0.03;
    obs.x[0] += 0.1;
    runner.update(&obs.view());
    runner.sample(3.0, 0.1, &obs.view(), &mut params).unwrap();
    for k in 0..21 {
        match &params.refs[0][k] {
            TaskReference::Pose(p) => assert_eq!(*p, robot.world_from_ee_start),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn reach_goes_to_target_a_with_the_start_orientation() {
    let plan = Arc::new(
        engine()
            .compile_file(&root().join("behaviours/reach.rhai"))
            .unwrap(),
    );
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(21);
    runner.update(&observation(0.0, &robot).view());
    let obs = observation(2.0, &robot);
    runner.update(&obs.view());
    runner.sample(2.0, 0.1, &obs.view(), &mut params).unwrap();
    // the 3 s line ends at 3.0 s = knot 10; from 4 s the hold stage holds it
    match &params.refs[0][10] {
        TaskReference::Pose(p) => {
            assert!((p.translation.vector - nalgebra::Vector3::new(1.3, 0.2, 0.7)).norm() < 1e-12);
            assert!(p.rotation.angle_to(&robot.world_from_ee_start.rotation) < 1e-12);
        }
        other => panic!("{other:?}"),
    }
}

/// The door may start ajar (`door.initial_angle_rad`): the frames at the world's start are then those of the open
/// leaf, but the self-closing door is shut before the EE gets there, so door.rhai takes every keypoint on the
/// closed door: its references are those of the door starting closed.
#[test]
fn door_keypoints_are_those_of_the_closed_door_when_it_starts_ajar() {
    let file = root().join("behaviours/door.rhai");
    let text = std::fs::read_to_string(root().join("sim/worlds/door.toml")).unwrap();
    assert!(text.contains("initial_angle_rad = 0.0"));
    let world = |angle: f64| {
        let t = text.replace(
            "initial_angle_rad = 0.0",
            &format!("initial_angle_rad = {angle}"),
        );
        Arc::new(
            wbmpc_core::world::World::from_toml_str(&t, std::path::Path::new("d.toml")).unwrap(),
        )
    };
    let (closed, ajar) = (world(0.0), world(5f64.to_radians()));
    let handle_moved = closed
        .frame("door/handle", &closed.initial_joints())
        .unwrap()
        .translation
        .vector
        - ajar
            .frame("door/handle", &ajar.initial_joints())
            .unwrap()
            .translation
            .vector;
    assert!(
        handle_moved.norm() > 0.05,
        "the start frames differ: {handle_moved}"
    );
    let runner = |w: Arc<wbmpc_core::world::World>| {
        let mut c = ctx();
        c.world = w;
        PlanRunner::new(Arc::new(
            BehaviourEngine::new(c).compile_file(&file).unwrap(),
        ))
    };
    let (mut a, mut b) = (runner(closed), runner(ajar));
    let robot = robot();
    let (mut pa, mut pb) = (a.new_params(21), b.new_params(21));
    let mut compared = 0;
    for i in 0..90 {
        let obs = observation(i as f64 * 0.5, &robot);
        a.update(&obs.view());
        b.update(&obs.view());
        a.sample(obs.t, 0.1, &obs.view(), &mut pa).unwrap();
        b.sample(obs.t, 0.1, &obs.view(), &mut pb).unwrap();
        for (ra, rb) in pa.refs.iter().flatten().zip(pb.refs.iter().flatten()) {
            let d = match (ra, rb) {
                (TaskReference::Pose(x), TaskReference::Pose(y)) => {
                    (x.translation.vector - y.translation.vector).norm()
                        + x.rotation.angle_to(&y.rotation)
                }
                (TaskReference::Position2(x), TaskReference::Position2(y)) => (x - y).norm(),
                (TaskReference::Heading(x), TaskReference::Heading(y)) => (x - y).abs(),
                (TaskReference::Velocity(x), TaskReference::Velocity(y))
                | (TaskReference::Posture(x), TaskReference::Posture(y)) => (x - y).norm(),
                other => panic!("t = {}: different references {other:?}", obs.t),
            };
            assert!(d < 1e-9, "t = {}: {ra:?} vs {rb:?}", obs.t);
            compared += 1;
        }
    }
    assert!(compared > 1000, "{compared}");
}
