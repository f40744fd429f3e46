//! Language v2, numerically: paths timed by speed, circles that keep the orientation, posture
//! tracks, references relative to the base, gripper conditions; and the checks around them
//! (library function typos, a library without a manifest).
use crate::common::*;
use nalgebra::{Isometry3, Translation3, Vector3};
use std::sync::Arc;
use wbmpc_behaviour::*;
use wbmpc_core::ocp::TaskReference;
use wbmpc_core::GripperState;

const DT: f64 = 0.1;
const KNOTS: usize = 21;

/// Stage 0's references of task 0 at knots k = 0..KNOTS, sampled at time t.
fn sample(plan: &Arc<Plan>, obs: &Obs, t: f64) -> Vec<TaskReference> {
    let mut runner = PlanRunner::new(plan.clone());
    let mut params = runner.new_params(KNOTS);
    let mut start = Obs {
        m: obs.m.clone(),
        world_from_ee: obs.world_from_ee,
    };
    start.m.t = 0.0;
    runner.update(&start.view());
    let mut now = Obs {
        m: obs.m.clone(),
        world_from_ee: obs.world_from_ee,
    };
    now.m.t = t;
    runner.update(&now.view());
    runner.sample(t, DT, &now.view(), &mut params).unwrap();
    params.refs[0].clone()
}

fn position(r: &TaskReference) -> Vector3<f64> {
    match r {
        TaskReference::Pose(p) | TaskReference::PoseInBase(p) => p.translation.vector,
        other => panic!("not a pose: {other:?}"),
    }
}

#[test]
fn a_path_is_timed_by_its_legs_lengths() {
    let plan = Arc::new(compile_ok(
        "path.rhai",
        r#"let c = vec3(1.0, 0.0, 0.6);
let b = behaviour("wipe");
b.stage("square", #{ duration: 10, tasks: [ee_position(path([c, c + vec3(0.2, 0, 0), c + vec3(0.2, 0.1, 0), c], 0.1))] });
b
"#,
    ));
    let st = &plan.stages()[0].tasks[0];
    // 0.2 m, 0.1 m and sqrt(0.05) m at 0.1 m/s
    let expected = 2.0 + 1.0 + 0.05f64.sqrt() / 0.1;
    assert!((st.reference.duration() - expected).abs() < 1e-12);
    let obs = observation(0.0, &robot());
    let refs = sample(&plan, &obs, 0.0);
    // knot 10 = 1 s: half way along the first 0.2 m leg; knot 20 = 2 s: its corner
    assert!((position(&refs[10]) - Vector3::new(1.1, 0.0, 0.6)).norm() < 1e-9);
    assert!((position(&refs[20]) - Vector3::new(1.2, 0.0, 0.6)).norm() < 1e-9);
}

#[test]
fn a_path_after_a_measured_start_needs_a_fixed_point_first() {
    let (_, e) = compile_err(
        "bad_path.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_position(hold().path([vec3(1, 0, 0.6)], 0.1))] });\nb\n",
    );
    assert!(e.contains("line_to(point, seconds) first"), "{e}");
    let (_, e) = compile_err(
        "zero_leg.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_position(path([vec3(1, 0, 0.6), vec3(1, 0, 0.6)], 0.1))] });\nb\n",
    );
    assert!(
        e.contains("path point 1 is where the path already is"),
        "{e}"
    );
}

#[test]
fn circle_about_turns_the_position_and_keeps_the_orientation() {
    let plan = Arc::new(compile_ok(
        "circle.rhai",
        r#"let b = behaviour("circle");
b.stage("c", #{ duration: 5, tasks: [ee_pose(circle_about(ee().position + vec3(0, 0.1, 0), vec3(0, 0, 1), deg(180), 2.0))] });
b
"#,
    ));
    let r = robot();
    let obs = observation(0.0, &r);
    let refs = sample(&plan, &obs, 0.0);
    let start = r.world_from_ee_start;
    let TaskReference::Pose(end) = refs[20] else {
        panic!()
    };
    // half a turn about a centre 0.1 m to the left: 0.2 m to the left, same orientation
    let expected = start.translation.vector + Vector3::new(0.0, 0.2, 0.0);
    assert!((end.translation.vector - expected).norm() < 1e-9);
    assert!(end.rotation.angle_to(&start.rotation) < 1e-9);
}

#[test]
fn posture_tracks_move_in_joint_space_from_the_measured_posture() {
    let plan = Arc::new(compile_ok(
        "posture.rhai",
        r#"let q = ready_pose();
q[0] = 0.5;
let b = behaviour("posture");
b.stage("p", #{ duration: 5, tasks: [posture(line_to(q, 2.0).wait(1.0).line_to(ready_pose(), 1.0))] });
b
"#,
    ));
    let r = robot();
    let obs = observation(0.0, &r);
    let refs = sample(&plan, &obs, 0.0);
    let q = |k: usize| match &refs[k] {
        TaskReference::Posture(q) => q.clone(),
        other => panic!("{other:?}"),
    };
    assert!((q(10)[0] - 0.25).abs() < 1e-12, "half way at 1 s");
    assert!((q(20)[0] - 0.5).abs() < 1e-12);
    assert!((q(20)[1] - r.ready_pose[1]).abs() < 1e-12);
    let mut runner = PlanRunner::new(plan.clone());
    let mut params = runner.new_params(KNOTS);
    runner.update(&obs.view());
    runner.sample(0.0, DT, &obs.view(), &mut params).unwrap();
    let before = crate::alloc::allocations();
    runner.sample(0.5, DT, &obs.view(), &mut params).unwrap();
    assert_eq!(
        crate::alloc::allocations() - before,
        0,
        "sampling a posture track allocates nothing"
    );
    let (_, e) = compile_err(
        "bad_posture.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [posture(line_to([0, 0], 1.0))] });\nb\n",
    );
    assert!(e.contains("has 2 joint angles; the arm has 7"), "{e}");
}

#[test]
fn in_base_references_move_with_the_measured_base() {
    let plan = Arc::new(compile_ok(
        "carry.rhai",
        r#"let b = behaviour("carry");
b.stage("carry", #{ end_when: all([elapsed(1), tracking_error_below(0.01)]), timeout: 5, tasks: [ee_pose(hold().in_base()), base_position(line_by(vec3(1, 0, 0), 4.0))] });
b.stage("after", #{ duration: 1, tasks: [ee_pose(hold())] });
b
"#,
    ));
    let r = robot();
    let mut runner = PlanRunner::new(plan.clone());
    let mut params = runner.new_params(KNOTS);
    let obs = observation(0.0, &r);
    runner.update(&obs.view());
    // the base has driven 0.5 m, the arm did not move: the reference is the start EE on the base
    let mut moved = observation(2.0, &r);
    moved.m.x[0] += 0.5;
    moved.world_from_ee =
        Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.0), Default::default())
            * r.world_from_ee_start;
    runner.sample(2.0, DT, &moved.view(), &mut params).unwrap();
    let base_from_ee = r.world_from_base_start.inverse() * r.world_from_ee_start;
    match &params.refs[0][0] {
        TaskReference::PoseInBase(p) => {
            assert!((p.translation.vector - base_from_ee.translation.vector).norm() < 1e-12)
        }
        other => panic!("{other:?}"),
    }
    // the condition compares in the base frame: the EE is where it should be on the base
    runner.update(&moved.view());
    assert_eq!(runner.current_stage().1, "after");
    // the same EE 5 cm off its place on the base is not
    let mut runner = PlanRunner::new(plan.clone());
    runner.update(&obs.view());
    moved.world_from_ee.translation.vector.y += 0.05;
    runner.update(&moved.view());
    assert_eq!(runner.current_stage().1, "carry");
    let (_, e) = compile_err(
        "base_in_base.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [base_position(hold().in_base())] });\nb\n",
    );
    assert!(
        e.contains("base_position references are in the world"),
        "{e}"
    );
}

#[test]
fn gripper_conditions_read_the_fingers_state() {
    let plan = Arc::new(compile_ok(
        "fingers.rhai",
        r#"let b = behaviour("fingers");
b.stage("close", #{ tasks: [ee_pose(hold())], end_when: gripper_closed(), timeout: 5, on_start: close_gripper() });
b.stage("hold", #{ tasks: [ee_pose(hold())], end_when: grasped(), timeout: 5, on_end: open_gripper() });
b.stage("open", #{ tasks: [ee_pose(hold())], end_when: released(), timeout: 5 });
b.stage("end", #{ duration: 1, tasks: [ee_pose(hold())] });
b
"#,
    ));
    let r = robot();
    let mut runner = PlanRunner::new(plan.clone());
    let mut obs = observation(0.0, &r);
    let stage_at = |runner: &mut PlanRunner, obs: &Obs| {
        runner.update(&obs.view());
        runner.current_stage().1.to_string()
    };
    assert_eq!(stage_at(&mut runner, &obs), "close");
    obs.m.t = 0.1;
    obs.m.gripper = GripperState::Closing;
    assert_eq!(stage_at(&mut runner, &obs), "close", "still moving");
    obs.m.t = 0.2;
    obs.m.gripper = GripperState::Closed;
    assert_eq!(stage_at(&mut runner, &obs), "hold");
    obs.m.t = 0.3;
    obs.m.grasped = true;
    assert_eq!(stage_at(&mut runner, &obs), "open");
    // the open command went out; the hand let go but the fingers are still opening
    obs.m.t = 0.4;
    obs.m.grasped = false;
    obs.m.gripper = GripperState::Opening;
    assert_eq!(
        stage_at(&mut runner, &obs),
        "open",
        "released() waits for the fingers"
    );
    obs.m.t = 0.5;
    obs.m.gripper = GripperState::Open;
    assert_eq!(stage_at(&mut runner, &obs), "end");
}

#[test]
fn a_misspelt_library_function_gets_the_librarys_name() {
    let (_, e) = compile_err(
        "rech.rhai",
        "import \"arm\" as arm;\nlet b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [arm::rech(ee(), 1.0, 1.0)] });\nb\n",
    );
    assert!(e.contains("did you mean 'arm::reach'?"), "{e}");
    let (_, e) = compile_err(
        "far.rhai",
        "import \"arm\" as arm;\nlet b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [arm::zzzzzzzz(1)] });\nb\n",
    );
    assert!(
        e.contains("library \"arm\" has ") && e.contains("reach"),
        "{e}"
    );
}

#[test]
fn a_library_folder_without_a_manifest_compiles_with_a_warning() {
    let lib = temp_dir("nomanifest");
    write(&lib, "tools.rhai", "fn still() { ee_pose(hold()) }\n");
    let dir = temp_dir("nomanifest-main");
    let p = write(
        &dir,
        "main.rhai",
        "import \"tools\" as tools;\nlet b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [tools::still()] });\nb\n",
    );
    let ctx = ctx_with(vec![lib.clone(), root().join("stdlib")]);
    let plan = BehaviourEngine::new(ctx.clone()).compile_file(&p).unwrap();
    assert_eq!(plan.warnings().len(), 1, "{:?}", plan.warnings());
    assert!(plan.warnings()[0].contains("has no library.toml"));
    let report = check_file(&p, &ctx).unwrap().to_string();
    assert!(report.contains("warning: library \"tools\""), "{report}");
    // the stdlib has its manifest; a file beside the behaviour is not a library folder
    write(&dir, "local.rhai", "fn still() { ee_pose(hold()) }\n");
    let p = write(
        &dir,
        "main2.rhai",
        "import \"arm\" as arm;\nimport \"local\" as local;\nlet b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [local::still(), arm::centre(0.1)] });\nb\n",
    );
    let plan = BehaviourEngine::new(ctx).compile_file(&p).unwrap();
    assert!(plan.warnings().is_empty(), "{:?}", plan.warnings());
}

#[test]
fn check_prints_rounded_numbers_and_waits_for_tracks_in_the_dry_run() {
    let dir = temp_dir("rounded");
    let p = write(
        &dir,
        "r2.rhai",
        r#"let b = behaviour("r");
b.stage("a", #{ tasks: [ee_pose(line_to(ee().moved(vec3(0.1, 0, 0)), 3.0)).weight(0.1 + 0.2)], end_when: joint_above("door/hinge", deg(60)), timeout: 10 });
b.stage("b", #{ duration: 1, tasks: [ee_pose(hold())] });
b
"#,
    );
    let report = check_file(&p, &ctx()).unwrap().to_string();
    assert!(report.contains("ee_pose x0.3"), "{report}");
    assert!(report.contains("door/hinge > 1.0472"), "{report}");
    // the second stage starts once the first one's 3 s line is done
    assert!(report.contains(">= 3.00 s  b"), "{report}");
}
