//! W and references around stage switches, checked numerically: the knots before t_s keep the
//! current stage, the knots after it get the next one (the paper's predictive transition).
use crate::alloc::allocations;
use crate::common::*;
use nalgebra::Vector2;
use std::sync::Arc;
use wbmpc_behaviour::*;
use wbmpc_core::ocp::{TaskId, TaskReference, WeightMatrix};

const DT: f64 = 0.1;
const KNOTS: usize = 21;

fn base_ref(r: &TaskReference) -> Vector2<f64> {
    match r {
        TaskReference::Position2(p) => *p,
        other => panic!("not a base reference: {other:?}"),
    }
}

fn pose_ref(r: &TaskReference) -> nalgebra::Isometry3<f64> {
    match r {
        TaskReference::Pose(p) => *p,
        other => panic!("not a pose reference: {other:?}"),
    }
}

const TRANSITION: &str = r#"
let b = behaviour("switch");
b.manipulability(0.0);
b.stage("a", #{ duration: 7.0, tasks: [ee_pose(hold()).weight(100), base_position(line_by(vec3(-1, 0, 0), 10.0)).weight(1)] });
b.stage("b", #{ duration: 8.0, tasks: [ee_pose(previous()).weight(1), base_position(previous()).weight(100)] });
b
"#;

#[test]
fn weights_switch_at_knots_after_t_s_exactly_like_the_weight_matrix_helper() {
    let plan = Arc::new(compile_ok("switch.rhai", TRANSITION));
    let robot = robot();
    let mut runner = PlanRunner::new(plan.clone());
    let mut params = runner.new_params(KNOTS);
    let start = observation(0.0, &robot);
    runner.update(&start.view());
    let ee = TaskId(0);
    let base = TaskId(1);
    assert_eq!(plan.tasks()[0].name, "ee_pose");
    assert_eq!(plan.tasks()[1].name, "base_position");
    for &t in &[5.0, 6.0, 6.55, 6.9, 6.95, 7.0] {
        let obs = observation(t, &robot);
        assert!(
            runner.update(&obs.view()).is_empty(),
            "no event before 7 s (t = {t})"
        );
        runner.sample(t, DT, &obs.view(), &mut params).unwrap();
        let mut expected = WeightMatrix::zeros(2, KNOTS);
        expected.set_switch(ee, t, DT, 7.0, 100.0, 1.0);
        expected.set_switch(base, t, DT, 7.0, 1.0, 100.0);
        assert_eq!(
            params.weights.row(ee),
            expected.row(ee),
            "ee weights at t = {t}"
        );
        assert_eq!(
            params.weights.row(base),
            expected.row(base),
            "base weights at t = {t}"
        );
        assert!(params.manipulability_weight.iter().all(|&w| w == 0.0));
    }
    // at 6.55 s: knots 0..=4 (up to 6.95 s) are stage a, knots 5.. (from 7.05 s) stage b
    let obs = observation(6.55, &robot);
    runner.sample(6.55, DT, &obs.view(), &mut params).unwrap();
    assert_eq!(&params.weights.row(ee)[..5], &[100.0; 5]);
    assert!(params.weights.row(ee)[5..].iter().all(|&w| w == 1.0));
    // the base line runs on stage a's clock across the switch: x = -(t + k dt) / 10
    let base0 = Vector2::new(robot.start_x[0], robot.start_x[1]);
    for k in 0..KNOTS {
        let tau: f64 = 6.55 + DT * k as f64;
        let want = base0 + Vector2::new(-(tau / 10.0).min(1.0), 0.0);
        let got = base_ref(&params.refs[1][k]);
        assert!((got - want).norm() < 1e-12, "knot {k}: {got} vs {want}");
        // and the EE holds the pose measured at the start throughout
        let p = pose_ref(&params.refs[0][k]);
        assert!(
            (p.translation.vector - robot.world_from_ee_start.translation.vector).norm() < 1e-12
        );
    }
    // the switch itself: after 7 s the runner is in stage b and all knots have its weights
    let obs = observation(7.01, &robot);
    let events = runner.update(&obs.view());
    assert_eq!(
        events,
        vec![
            StageEvent::StageEnded {
                stage: "a".into(),
                t: 7.0
            },
            StageEvent::StageStarted {
                stage: "b".into(),
                index: 1,
                t: 7.0
            }
        ]
    );
    runner.sample(7.01, DT, &obs.view(), &mut params).unwrap();
    assert!(params.weights.row(ee).iter().all(|&w| w == 1.0));
    assert!(params.weights.row(base).iter().all(|&w| w == 100.0));
    let want = base0 + Vector2::new(-0.701, 0.0);
    assert!((base_ref(&params.refs[1][0]) - want).norm() < 1e-12);
}

#[test]
fn a_snapshot_reference_after_the_switch_is_predicted_then_measured() {
    // stage b holds the base where it is at b's start: before the switch that is predicted from
    // stage a's base line at 7 s; once b starts it is what was measured then
    let plan = Arc::new(compile_ok(
        "snap.rhai",
        r#"
let b = behaviour("snap");
b.stage("a", #{ duration: 7, tasks: [base_position(line_by(vec3(-1, 0, 0), 10)).weight(1)] });
b.stage("b", #{ duration: 8, tasks: [base_position(hold()).weight(100)] });
b
"#,
    ));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(KNOTS);
    runner.update(&observation(0.0, &robot).view());
    let obs = observation(6.5, &robot);
    runner.update(&obs.view());
    runner.sample(6.5, DT, &obs.view(), &mut params).unwrap();
    // knots 0..=5 (6.5 .. 7.0 s) in stage a, k > 5 in stage b holding the predicted (-0.7, 0)
    for k in 0..KNOTS {
        let tau = 6.5 + DT * k as f64;
        let got = base_ref(&params.refs[0][k]);
        if k <= 5 {
            assert!(
                (got - Vector2::new(-tau / 10.0, 0.0)).norm() < 1e-12,
                "knot {k}: {got}"
            );
            assert_eq!(params.weights.get(TaskId(0), k), 1.0);
        } else {
            assert!(
                (got - Vector2::new(-0.7, 0.0)).norm() < 1e-12,
                "knot {k}: {got}"
            );
            assert_eq!(params.weights.get(TaskId(0), k), 100.0);
        }
    }
    // the robot lagged: at the switch it is at (-0.2, 0.05); stage b holds exactly that
    let mut late = observation(7.01, &robot);
    late.x[0] = -0.2;
    late.x[1] = 0.05;
    runner.update(&late.view());
    runner.sample(7.01, DT, &late.view(), &mut params).unwrap();
    for k in 0..KNOTS {
        assert!((base_ref(&params.refs[0][k]) - Vector2::new(-0.2, 0.05)).norm() < 1e-12);
    }
}

#[test]
fn ramps_start_at_the_predicted_switch_and_absent_tasks_are_off() {
    let plan = Arc::new(compile_ok(
        "ramp.rhai",
        r#"
let b = behaviour("ramp");
b.stage("a", #{ duration: 2, tasks: [ee_pose(hold()).weight(10)] });
b.stage("b", #{ duration: 5, manipulability: 0.5, tasks: [base_position(hold()).weight(100).ramp(0, 1.0), wheel_velocity(0).weight(3)] });
b
"#,
    ));
    let robot = robot();
    let mut runner = PlanRunner::new(plan.clone());
    let mut params = runner.new_params(KNOTS);
    runner.update(&observation(0.0, &robot).view());
    let t = 1.25;
    let obs = observation(t, &robot);
    runner.sample(t, DT, &obs.view(), &mut params).unwrap();
    let (ee, base, wheels) = (TaskId(0), TaskId(1), TaskId(2));
    for k in 0..KNOTS {
        let tau = t + DT * k as f64;
        let in_b = (k as f64) > (2.0 - t) / DT;
        assert_eq!(
            params.weights.get(ee, k),
            if in_b { 0.0 } else { 10.0 },
            "ee at knot {k}"
        );
        let want_base = if in_b {
            (100.0 * (tau - 2.0)).clamp(0.0, 100.0)
        } else {
            0.0
        };
        assert!(
            (params.weights.get(base, k) - want_base).abs() < 1e-9,
            "base at knot {k}: {}",
            params.weights.get(base, k)
        );
        assert_eq!(params.weights.get(wheels, k), if in_b { 3.0 } else { 0.0 });
        assert_eq!(
            params.manipulability_weight[k],
            if in_b { 0.5 } else { 0.01 }
        );
        match &params.refs[2][k] {
            TaskReference::Velocity(v) => assert!(v.iter().all(|&x| x == 0.0) && v.len() == 2),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn a_condition_ended_stage_is_not_previewed() {
    let plan = Arc::new(compile_ok(
        "cond.rhai",
        r#"
let b = behaviour("cond");
b.stage("grasp", #{ tasks: [ee_pose(hold()).weight(10)], end_when: grasped(), timeout: 3 });
b.stage("carry", #{ tasks: [base_position(hold()).weight(100)] });
b
"#,
    ));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(KNOTS);
    runner.update(&observation(0.0, &robot).view());
    let obs = observation(2.5, &robot);
    assert!(runner.update(&obs.view()).is_empty());
    runner.sample(2.5, DT, &obs.view(), &mut params).unwrap();
    assert!(params.weights.row(TaskId(0)).iter().all(|&w| w == 10.0));
    assert!(params.weights.row(TaskId(1)).iter().all(|&w| w == 0.0));
    let mut held = observation(2.6, &robot);
    held.grasped = true;
    let events = runner.update(&held.view());
    assert_eq!(
        events[1],
        StageEvent::StageStarted {
            stage: "carry".into(),
            index: 1,
            t: 2.6
        }
    );
    runner.sample(2.6, DT, &held.view(), &mut params).unwrap();
    assert!(params.weights.row(TaskId(1)).iter().all(|&w| w == 100.0));
}

#[test]
fn sampling_does_not_allocate() {
    let plan = Arc::new(compile_ok("switch.rhai", TRANSITION));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(KNOTS);
    let mut obs = observation(0.0, &robot);
    runner.update(&obs.view());
    runner.sample(0.0, DT, &obs.view(), &mut params).unwrap();
    let before = allocations();
    for i in 0..1500 {
        obs.t = i as f64 * 0.01;
        runner.sample(obs.t, DT, &obs.view(), &mut params).unwrap();
    }
    assert_eq!(allocations() - before, 0, "sample() allocated");
}

#[test]
fn wrong_shaped_params_are_an_error_not_a_panic() {
    let plan = Arc::new(compile_ok("switch.rhai", TRANSITION));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params =
        wbmpc_core::ocp::HorizonParams::new(&[], KNOTS, |_| TaskReference::Heading(0.0));
    let e = runner
        .sample(0.0, DT, &observation(0.0, &robot).view(), &mut params)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "horizon parameters hold 0 tasks, the plan's controller layout has 2"
    );
}

#[test]
fn several_switches_inside_one_horizon_are_all_previewed() {
    // four 0.5 s stages inside a 2 s horizon: each knot gets the stage its time falls in
    let plan = Arc::new(compile_ok(
        "many.rhai",
        r#"
let b = behaviour("many");
b.stage("s1", #{ duration: 0.5, tasks: [ee_pose(hold()).weight(1)] });
b.stage("s2", #{ duration: 0.5, tasks: [ee_pose(hold()).weight(2)] });
b.stage("s3", #{ duration: 0.5, tasks: [ee_pose(hold()).weight(3)] });
b.stage("s4", #{ duration: 0.5, tasks: [ee_pose(hold()).weight(4)] });
b
"#,
    ));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(KNOTS);
    let obs = observation(0.0, &robot);
    runner.update(&obs.view());
    let t = 0.05;
    runner.sample(t, DT, &obs.view(), &mut params).unwrap();
    for k in 0..KNOTS {
        let kf = k as f64;
        let want = if kf > (1.5 - t) / DT {
            4.0
        } else if kf > (1.0 - t) / DT {
            3.0
        } else if kf > (0.5 - t) / DT {
            2.0
        } else {
            1.0
        };
        assert_eq!(params.weights.get(TaskId(0), k), want, "knot {k}");
    }
    // past the last stage's end the horizon holds the last stage
    let obs = observation(1.9, &robot);
    runner.update(&obs.view());
    runner.sample(1.9, DT, &obs.view(), &mut params).unwrap();
    assert!(params.weights.row(TaskId(0)).iter().all(|&w| w == 4.0));
}
