//! Every stdlib piece used by a test, with the plan it produces checked numerically.
use crate::common::*;
use nalgebra::{Isometry3, Vector2, Vector3};
use std::sync::Arc;
use wbmpc_behaviour::*;
use wbmpc_core::ocp::{TaskId, TaskKind, TaskReference};

fn sample_at(plan: Plan, t: f64, knots: usize) -> (Arc<Plan>, wbmpc_core::ocp::HorizonParams) {
    let plan = Arc::new(plan);
    let robot = robot();
    let mut runner = PlanRunner::new(plan.clone());
    let mut params = runner.new_params(knots);
    let mut obs = observation(0.0, &robot);
    runner.update(&obs.view());
    obs.t = t;
    runner.update(&obs.view());
    runner.sample(t, 0.1, &obs.view(), &mut params).unwrap();
    (plan, params)
}

fn pose(r: &TaskReference) -> Isometry3<f64> {
    match r {
        TaskReference::Pose(p) => *p,
        other => panic!("{other:?}"),
    }
}

const ARM: &str = r#"
import "arm" as arm;
let start = frame("panda_grasptarget");
let target = pose(vec3(1.0, 0.2, 0.8), start.rotation);
let b = behaviour("arm pieces");
b.stage("reach", #{ duration: 4, tasks: [arm::reach(target, 2.0, 3.0)] });
b.stage("hold", #{ duration: 1, tasks: [arm::hold_pose(100.0)] });
b.stage("hold_at", #{ duration: 1, tasks: [arm::hold_at(target, 50.0)] });
b.stage("line", #{ duration: 3, tasks: [arm::follow_line(vec3(0, 0.3, 0), 2.0, 10.0)] });
b.stage("retract", #{ duration: 3, tasks: [arm::retract(7.0)] });
b
"#;

#[test]
fn arm_reach_hold_and_hold_at() {
    let plan = compile_ok("arm.rhai", ARM);
    let robot = robot();
    let start = robot.world_from_ee_start;
    let target = Vector3::new(1.0, 0.2, 0.8);
    let (plan, params) = sample_at(plan, 0.0, 31);
    assert_eq!(
        plan.tasks()
            .iter()
            .map(|t| t.name.as_str())
            .collect::<Vec<_>>(),
        ["ee_pose", "posture"]
    );
    // reach: a straight line from the start to the target in 2 s, then held; weight 3
    for k in [0usize, 5, 10, 20, 30] {
        let s = (0.1 * k as f64 / 2.0).min(1.0);
        let want = start.translation.vector.lerp(&target, s);
        assert!(
            (pose(&params.refs[0][k]).translation.vector - want).norm() < 1e-12,
            "knot {k}"
        );
        assert_eq!(params.weights.get(TaskId(0), k), 3.0);
    }
    // hold (4..5 s) and hold_at (5..6 s): the target, weights 100 then 50
    let (_, params) = sample_at(compile_ok("arm.rhai", ARM), 3.95, 21);
    for k in [2usize, 10, 19] {
        assert!(
            (pose(&params.refs[0][k]).translation.vector - target).norm() < 1e-12,
            "knot {k}"
        );
    }
    assert_eq!(params.weights.get(TaskId(0), 0), 3.0);
    assert_eq!(params.weights.get(TaskId(0), 2), 100.0);
    assert_eq!(params.weights.get(TaskId(0), 12), 50.0);
}

#[test]
fn follow_line_and_retract_values() {
    let plan = compile_ok(
        "line.rhai",
        r#"
import "arm" as arm;
let b = behaviour("line");
b.stage("line", #{ duration: 3, tasks: [arm::follow_line(vec3(0, 0.3, 0), 2.0, 10.0)] });
b.stage("retract", #{ duration: 3, tasks: [arm::retract(7.0)] });
b
"#,
    );
    let robot = robot();
    let start = robot.world_from_ee_start;
    let (plan, params) = sample_at(plan, 2.55, 11);
    let (ee, posture) = (TaskId(0), TaskId(1));
    assert_eq!(plan.tasks()[1].kind, TaskKind::Posture);
    // knots 0..=4 (2.55..2.95 s): the line's end (held), k >= 5: retract to ready with weight 7
    for k in 0..11 {
        if k <= 4 {
            let want = start.translation.vector + Vector3::new(0.0, 0.3, 0.0);
            assert!((pose(&params.refs[ee.0][k]).translation.vector - want).norm() < 1e-12);
            assert_eq!(params.weights.get(ee, k), 10.0);
            assert_eq!(params.weights.get(posture, k), 0.0);
        } else {
            assert_eq!(params.weights.get(ee, k), 0.0);
            assert_eq!(params.weights.get(posture, k), 7.0);
            match &params.refs[posture.0][k] {
                TaskReference::Posture(q) => assert_eq!(q, &robot.ready_pose),
                other => panic!("{other:?}"),
            }
        }
    }
}

/// `arm::centre` is a posture task of its own (named `joint_centre`, so it is not merged with
/// `arm::retract`'s posture task) towards the ready pose, with the weight it is given, in its stage only.
#[test]
fn centre_is_a_named_posture_task_towards_ready() {
    let plan = compile_ok(
        "centre.rhai",
        r#"
import "arm" as arm;
let b = behaviour("centre");
b.stage("hold", #{ duration: 1, tasks: [arm::hold_pose(100.0), arm::centre(0.02)] });
b.stage("retract", #{ duration: 3, tasks: [arm::retract(7.0)] });
b
"#,
    );
    let robot = robot();
    let (plan, params) = sample_at(plan, 0.0, 21);
    let names: Vec<_> = plan.tasks().iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["ee_pose", "joint_centre", "posture"]);
    assert_eq!(plan.tasks()[1].kind, TaskKind::Posture);
    let (centre, retract) = (TaskId(1), TaskId(2));
    for k in 0..21 {
        // the hold stage ends at 1 s: knots k > 10 are the retract stage's
        let (want_centre, want_retract) = if k <= 10 { (0.02, 0.0) } else { (0.0, 7.0) };
        assert_eq!(params.weights.get(centre, k), want_centre, "knot {k}");
        assert_eq!(params.weights.get(retract, k), want_retract, "knot {k}");
        if k <= 10 {
            match &params.refs[centre.0][k] {
                TaskReference::Posture(q) => assert_eq!(q, &robot.ready_pose),
                other => panic!("{other:?}"),
            }
        }
    }
}

#[test]
fn reach_via_approach_goes_through_the_pre_grasp_pose() {
    let plan = compile_ok(
        "approach.rhai",
        r#"
import "arm" as arm;
let b = behaviour("approach");
b.stage("grasp", #{ duration: 6, tasks: [arm::reach_via_approach(frame("door/handle"), 0.1, 5, 100)] });
b
"#,
    );
    let (_, params) = sample_at(plan, 0.0, 61);
    let handle = door_world().frames["door/handle"];
    // the handle's z axis points along +x, so the pre-grasp pose is 0.1 m before it in x
    let pre = pose(&params.refs[0][30]); // 3 s = 60 % of 5 s
    assert!(
        (pre.translation.vector - (handle.translation.vector - Vector3::new(0.1, 0.0, 0.0))).norm()
            < 1e-9,
        "{pre}"
    );
    assert!(pre.rotation.angle_to(&handle.rotation) < 1e-9);
    let end = pose(&params.refs[0][50]);
    assert!((end.translation.vector - handle.translation.vector).norm() < 1e-9);
    assert_eq!(params.weights.get(TaskId(0), 0), 100.0);
}

#[test]
fn base_lock_drive_to_drive_to_pose_and_drive_by() {
    let plan = compile_ok(
        "base.rhai",
        r#"
import "arm" as arm;
import "base" as base;
let goal = pose(vec3(2.0, 1.0, 0.0), rot_rpy(0, 0, deg(90)));
let b = behaviour("base pieces");
b.stage("lock", #{ duration: 1, tasks: [arm::hold_pose(10.0), base::lock(100.0)] });
b.stage("drive", #{ duration: 2, tasks: [base::drive_to(vec2(1.0, 0.0), 2.0, 50.0)] });
b.stage("pose", #{ duration: 4, tasks: [base::drive_to_pose(goal, 4.0, 20.0)[0], base::drive_to_pose(goal, 4.0, 20.0)[1]] });
b.stage("back", #{ duration: 2, tasks: [arm::hold_pose(1.0)] + [base::drive_by(vec3(-1.0, 0, 0), 2.0, 5.0)] });
b
"#,
    );
    let names: Vec<String> = plan.tasks().iter().map(|t| t.name.clone()).collect();
    assert_eq!(
        names,
        ["ee_pose", "wheel_velocity", "base_position", "base_heading"]
    );
    let (_, params) = sample_at(plan.clone(), 0.0, 31);
    // lock: zero wheel speeds, weight 100, for knots in [0, 1 s]
    match &params.refs[1][0] {
        TaskReference::Velocity(v) => assert_eq!(v.as_slice(), &[0.0, 0.0]),
        other => panic!("{other:?}"),
    }
    assert_eq!(params.weights.get(TaskId(1), 10), 100.0);
    assert_eq!(params.weights.get(TaskId(1), 11), 0.0);
    // drive (1..3 s): from the predicted base (0, 0) to (1, 0) in 2 s
    let base_at = |k: usize| match &params.refs[2][k] {
        TaskReference::Position2(p) => *p,
        other => panic!("{other:?}"),
    };
    assert!(
        (base_at(20) - Vector2::new(0.5, 0.0)).norm() < 1e-12,
        "{}",
        base_at(20)
    );
    assert_eq!(params.weights.get(TaskId(2), 20), 50.0);
    // pose (3..7 s): heading turns from 0 to 90 degrees over 4 s, position from (1, 0) to (2, 1)
    let (_, params) = sample_at(plan.clone(), 3.0, 41);
    let heading = |k: usize| match &params.refs[3][k] {
        TaskReference::Heading(h) => *h,
        other => panic!("{other:?}"),
    };
    assert!(
        (heading(20) - std::f64::consts::FRAC_PI_4).abs() < 1e-9,
        "{}",
        heading(20)
    );
    assert!((heading(40) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    match &params.refs[2][20] {
        // at 3.0 s "pose" has not started: its start is predicted from "drive"'s line end (1, 0)
        TaskReference::Position2(p) => assert!((p - Vector2::new(1.5, 0.5)).norm() < 1e-9, "{p}"),
        other => panic!("{other:?}"),
    }
    // back (7..9 s): by (-1, 0) in 2 s from the predicted start, "pose"'s end (2, 1)
    let (_, params) = sample_at(plan, 7.0, 21);
    match &params.refs[2][10] {
        TaskReference::Position2(p) => assert!((p - Vector2::new(1.5, 1.0)).norm() < 1e-9, "{p}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn hinge_swing_opened_and_beside() {
    let plan = compile_ok(
        "hinge.rhai",
        r#"
import "arm" as arm;
import "hinge" as hinge;
import "base" as base;
const HINGE = frame("door/hinge");
let b = behaviour("door pieces");
b.stage("grasp", #{ duration: 2, tasks: [arm::hold_at(frame("door/handle"), 100.0)] });
b.stage("open", #{ tasks: [hinge::swing(HINGE, deg(-60), 6.0, 100.0)], end_when: hinge::opened("door/hinge", deg(50)), timeout: 10 });
b.stage("block", #{ duration: 5, tasks: [arm::hold_pose(100.0), base::drive_to(hinge::beside(HINGE, 0.8), 5.0, 50.0)] });
b
"#,
    );
    match &plan.stages()[1].end {
        EndRule::When {
            condition: Condition::WorldJointAbove { joint, value },
            timeout,
            ..
        } => {
            assert_eq!(joint, "door/hinge");
            assert!((value - 50f64.to_radians()).abs() < 1e-12);
            assert_eq!(*timeout, 10.0);
        }
        other => panic!("{other:?}"),
    }
    let Reference::Position2(track) = &plan.stages()[2].tasks[1].reference else {
        panic!()
    };
    // beside: 0.8 m along the hinge's x axis from (2, -0.45)
    assert_eq!(
        track.segments[0].kind,
        SegmentKind::LineTo(Vector2::new(2.8, -0.45))
    );
    // the swing: predicted from the handle (stage 1 starts at 2 s), after 6 s turned by -60 degrees
    let (_, params) = sample_at(plan, 1.9, 81);
    let handle = door_world().frames["door/handle"];
    let hinge_p = Vector3::new(2.0, -0.45, 0.0);
    let end = pose(&params.refs[0][80]); // 9.9 s: the arc's end (2 + 6 s) is held
    let r = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -60f64.to_radians());
    let want = hinge_p + r * (handle.translation.vector - hinge_p);
    assert!(
        (end.translation.vector - want).norm() < 1e-9,
        "{} vs {want}",
        end.translation.vector
    );
    assert!((end.rotation.angle_to(&(r * handle.rotation))) < 1e-9);
    // half way, still on the circle about the hinge
    let mid = pose(&params.refs[0][51]);
    let radius = (handle.translation.vector - hinge_p).xy().norm();
    assert!(((mid.translation.vector - hinge_p).xy().norm() - radius).abs() < 1e-9);
}
