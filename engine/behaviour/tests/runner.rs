//! The runner's stage bookkeeping: conditions, timeouts, gripper events, plan swaps.
use crate::common::*;
use std::sync::Arc;
use wbmpc_behaviour::*;
use wbmpc_core::ocp::TaskId;

const DOOR: &str = r#"
const HANDLE = frame("door/handle");
let b = behaviour("door_like");
b.stage("grasp", #{ tasks: [ee_pose(hold(HANDLE)).weight(100)], end_when: ee_error_below(0.02), timeout: 10, on_end: close_gripper() });
b.stage("open", #{ tasks: [ee_pose(hold()).weight(100)], end_when: joint_above("door/hinge", 0.5), timeout: 5, on_timeout: "next" });
b.stage("release", #{ duration: 1, tasks: [ee_pose(hold()).weight(10), wheel_velocity(0).weight(100)], on_start: open_gripper() });
b
"#;

#[test]
fn conditions_timeouts_and_gripper_events() {
    let plan = Arc::new(compile_ok("door.rhai", DOOR));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut obs = observation(0.0, &robot);
    assert_eq!(
        runner.update(&obs.view()),
        vec![StageEvent::StageStarted {
            stage: "grasp".into(),
            index: 0,
            t: 0.0
        }]
    );
    // far from the handle: nothing happens
    obs.t = 1.0;
    assert!(runner.update(&obs.view()).is_empty());
    // the EE reaches the handle: grasp ends, the gripper closes, open starts
    obs.t = 2.0;
    obs.world_from_ee = door_world().frames["door/handle"];
    obs.world_from_ee.translation.vector.x += 0.01;
    assert_eq!(
        runner.update(&obs.view()),
        vec![
            StageEvent::StageEnded {
                stage: "grasp".into(),
                t: 2.0
            },
            StageEvent::Gripper {
                command: GripperCommand::Close,
                t: 2.0
            },
            StageEvent::StageStarted {
                stage: "open".into(),
                index: 1,
                t: 2.0
            },
        ]
    );
    // the door never opens: after 5 s the stage times out and (on_timeout: "next") release starts
    obs.t = 6.9;
    obs.world_joints = vec![("door/hinge".into(), 0.4)];
    assert!(runner.update(&obs.view()).is_empty());
    obs.t = 7.05;
    assert_eq!(
        runner.update(&obs.view()),
        vec![
            StageEvent::TimedOut {
                stage: "open".into(),
                t: 7.05
            },
            StageEvent::StageEnded {
                stage: "open".into(),
                t: 7.05
            },
            StageEvent::StageStarted {
                stage: "release".into(),
                index: 2,
                t: 7.05
            },
            StageEvent::Gripper {
                command: GripperCommand::Open,
                t: 7.05
            },
        ]
    );
    obs.t = 8.1;
    assert_eq!(
        runner.update(&obs.view()),
        vec![
            StageEvent::StageEnded {
                stage: "release".into(),
                t: 8.05
            },
            StageEvent::BehaviourFinished { t: 8.05, ok: true }
        ]
    );
    assert_eq!(runner.finished(), Some(true));
    assert_eq!(runner.current_stage(), (2, "release"));
}

#[test]
fn a_timeout_aborts_by_default_and_a_missing_world_joint_is_reported_once() {
    let plan = Arc::new(compile_ok(
        "abort.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"open\", #{ tasks: [ee_pose(hold())], end_when: joint_above(\"door/hinge\", 1), timeout: 2 });\nb.stage(\"next\", #{ tasks: [ee_pose(hold())] });\nb\n",
    ));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut obs = observation(0.0, &robot);
    obs.world_joints.clear();
    assert_eq!(
        runner.update(&obs.view()),
        vec![
            StageEvent::StageStarted {
                stage: "open".into(),
                index: 0,
                t: 0.0
            },
            StageEvent::ConditionError {
                stage: "open".into(),
                message: "world joint 'door/hinge' is not in the measured state".into()
            }
        ]
    );
    obs.t = 0.5;
    assert!(runner.update(&obs.view()).is_empty(), "reported once");
    obs.t = 1.0;
    assert!(runner.update(&obs.view()).is_empty());
    obs.t = 2.5;
    assert_eq!(
        runner.update(&obs.view()),
        vec![
            StageEvent::TimedOut {
                stage: "open".into(),
                t: 2.5
            },
            StageEvent::StageEnded {
                stage: "open".into(),
                t: 2.5
            },
            StageEvent::BehaviourFinished { t: 2.5, ok: false }
        ]
    );
    assert_eq!(runner.finished(), Some(false));
}

#[test]
fn start_when_keeps_the_previous_stage_running_until_the_condition() {
    let plan = Arc::new(compile_ok(
        "startwhen.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_pose(hold())] });\nb.stage(\"b\", #{ start: when(all([grasped(), elapsed(0.5)]), 4), tasks: [base_position(hold())] });\nb\n",
    ));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut obs = observation(0.0, &robot);
    runner.update(&obs.view());
    obs.grasped = true;
    obs.t = 0.9;
    assert!(
        runner.update(&obs.view()).is_empty(),
        "not before a's duration"
    );
    obs.t = 1.2;
    let ev = runner.update(&obs.view());
    assert_eq!(
        ev[1],
        StageEvent::StageStarted {
            stage: "b".into(),
            index: 1,
            t: 1.2
        }
    );
}

fn swap_plans() -> (Arc<Plan>, Arc<Plan>) {
    let a = compile_ok(
        "v1.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"one\", #{ duration: 2, tasks: [ee_pose(hold()).weight(100)] });\nb.stage(\"two\", #{ duration: 2, tasks: [ee_pose(hold()).weight(5), base_position(hold()).weight(1)] });\nb\n",
    );
    let b = compile_ok(
        "v2.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"one\", #{ duration: 2, tasks: [ee_pose(hold()).weight(70)] });\nb.stage(\"two\", #{ duration: 2, tasks: [ee_pose(hold()).weight(50)] });\nb\n",
    );
    assert_ne!(a.version(), b.version());
    (Arc::new(a), Arc::new(b))
}

#[test]
fn swap_at_the_stage_boundary_previews_and_then_runs_the_new_plan() {
    let (v1, v2) = swap_plans();
    let robot = robot();
    let mut runner = PlanRunner::new(v1);
    let mut params = runner.new_params(21);
    let mut obs = observation(0.0, &robot);
    runner.update(&obs.view());
    obs.t = 0.5;
    runner.swap(v2.clone(), SwapMode::AtStageBoundary).unwrap();
    assert!(runner.has_pending_swap());
    runner.sample(obs.t, 0.1, &obs.view(), &mut params).unwrap();
    // the current stage keeps the old weights; after its end the horizon previews v2's "two"
    let ee = params.weights.row(TaskId(0));
    assert!(ee[..=15].iter().all(|&w| w == 100.0), "{ee:?}");
    assert!(ee[16..].iter().all(|&w| w == 50.0), "{ee:?}");
    assert!(
        params.weights.row(TaskId(1)).iter().all(|&w| w == 0.0),
        "v2 has no base task"
    );
    obs.t = 2.01;
    let ev = runner.update(&obs.view());
    assert_eq!(
        ev,
        vec![
            StageEvent::StageEnded {
                stage: "one".into(),
                t: 2.0
            },
            StageEvent::PlanSwapped {
                version: v2.version(),
                t: 2.0
            },
            StageEvent::StageStarted {
                stage: "two".into(),
                index: 1,
                t: 2.0
            },
        ]
    );
    assert_eq!(runner.plan().version(), v2.version());
    runner.sample(obs.t, 0.1, &obs.view(), &mut params).unwrap();
    assert!(params
        .weights
        .row(TaskId(0))
        .iter()
        .take(19)
        .all(|&w| w == 50.0));
}

#[test]
fn swap_immediately_continues_the_stage_of_the_same_name() {
    let (v1, v2) = swap_plans();
    let robot = robot();
    let mut runner = PlanRunner::new(v1);
    let mut params = runner.new_params(5);
    let mut obs = observation(0.0, &robot);
    runner.update(&obs.view());
    obs.t = 0.5;
    runner.update(&obs.view());
    runner.swap(v2.clone(), SwapMode::Immediately).unwrap();
    assert!(!runner.has_pending_swap());
    assert_eq!(
        runner.stage_start(),
        Some(0.0),
        "the stage keeps its start time"
    );
    runner.sample(obs.t, 0.1, &obs.view(), &mut params).unwrap();
    assert!(params.weights.row(TaskId(0)).iter().all(|&w| w == 70.0));
    obs.t = 0.51;
    assert_eq!(
        runner.update(&obs.view()),
        vec![StageEvent::PlanSwapped {
            version: v2.version(),
            t: 0.5
        }]
    );
}

#[test]
fn a_plan_with_new_tasks_cannot_be_swapped_in() {
    let (v1, _) = swap_plans();
    let v3 = Arc::new(compile_ok("v3.rhai", "let b = behaviour(\"x\");\nb.stage(\"one\", #{ duration: 2, tasks: [posture(\"ready\")] });\nb\n"));
    let mut runner = PlanRunner::new(v1.clone());
    let e = runner.swap(v3, SwapMode::AtStageBoundary).unwrap_err();
    assert_eq!(e.kind, ScriptErrorKind::Swap);
    assert!(
        e.to_string().ends_with("v3.rhai: the edited behaviour adds task 'posture'; the running controller has ee_pose, base_position: restart the run to add tasks"),
        "{e}"
    );
    assert_eq!(
        runner.plan().version(),
        v1.version(),
        "the running plan stays"
    );
}

#[test]
fn allowed_contacts_follow_the_current_stage() {
    let plan = Arc::new(compile_ok(
        "contact.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"open\", #{ duration: 1, tasks: [ee_pose(hold())] });\nb.stage(\"block\", #{ duration: 1, tasks: [base_position(hold())], allow_contact: [\"door/leaf\"] });\nb\n",
    ));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut obs = observation(0.0, &robot);
    runner.update(&obs.view());
    assert!(runner.allowed_contacts().is_empty());
    obs.t = 1.05;
    runner.update(&obs.view());
    assert_eq!(runner.allowed_contacts(), ["door/leaf".to_string()]);
}

/// `reject_disturbances` reaches the parameters of the ticks in its stage (knot 0), not of the others.
#[test]
fn disturbance_rejection_follows_the_current_stage() {
    let plan = Arc::new(compile_ok(
        "reject.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"grasp\", #{ duration: 1, tasks: [ee_pose(hold())] });\nb.stage(\"hold\", #{ duration: 1, tasks: [ee_pose(hold())], reject_disturbances: true });\nb\n",
    ));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(21);
    let mut obs = observation(0.0, &robot);
    let mut seen = Vec::new();
    for t in [0.0, 0.95, 1.05, 1.9] {
        obs.t = t;
        runner.update(&obs.view());
        runner.sample(t, 0.1, &obs.view(), &mut params).unwrap();
        seen.push(params.reject_disturbances);
    }
    assert_eq!(
        seen,
        [false, false, true, true],
        "the switch entering the horizon at 0.95 s does not turn it on early"
    );
}

#[test]
fn a_swap_at_the_boundary_samples_exactly_like_the_plan_it_brings() {
    // the edited plan only renames the second stage: after the boundary every W and reference must
    // be what the unedited plan gives
    let text = |second: &str| {
        format!("let b = behaviour(\"x\");\nb.stage(\"hold\", #{{ duration: 3.5, tasks: [ee_pose(hold()).weight(1)] }});\nb.stage(\"{second}\", #{{ duration: 2, tasks: [ee_pose(hold()).weight(1)] }});\nb\n")
    };
    let v1 = Arc::new(compile_ok("r1.rhai", &text("second")));
    let v2 = Arc::new(compile_ok("r2.rhai", &text("second_v2")));
    let robot = robot();
    let mut plain = PlanRunner::new(v1.clone());
    let mut swapped = PlanRunner::new(v1);
    let mut pa = plain.new_params(21);
    let mut pb = swapped.new_params(21);
    let mut obs = observation(0.0, &robot);
    for i in 0..420 {
        obs.t = i as f64 * 0.01;
        obs.x[0] = 0.01 * obs.t;
        obs.world_from_ee.translation.vector.x = 0.5 + 0.02 * obs.t;
        if i == 59 {
            swapped.swap(v2.clone(), SwapMode::AtStageBoundary).unwrap();
        }
        plain.update(&obs.view());
        swapped.update(&obs.view());
        plain.sample(obs.t, 0.1, &obs.view(), &mut pa).unwrap();
        swapped.sample(obs.t, 0.1, &obs.view(), &mut pb).unwrap();
        assert_eq!(pa.weights, pb.weights, "t = {}", obs.t);
        assert_eq!(pa.refs, pb.refs, "t = {}", obs.t);
        assert_eq!(pa.manipulability_weight, pb.manipulability_weight);
    }
    assert_eq!(swapped.current_stage(), (1, "second_v2"));
}

#[test]
fn a_swap_into_a_stage_that_never_ends_happens_at_once() {
    let text = |w: f64| {
        format!("let b = behaviour(\"x\");\nb.stage(\"hold\", #{{ tasks: [ee_pose(hold()).weight({w:?})] }});\nb\n")
    };
    let v1 = Arc::new(compile_ok("e1.rhai", &text(1.0)));
    let v2 = Arc::new(compile_ok("e2.rhai", &text(9.0)));
    let robot = robot();
    let mut runner = PlanRunner::new(v1);
    let mut params = runner.new_params(3);
    let mut obs = observation(0.0, &robot);
    runner.update(&obs.view());
    obs.t = 4.0;
    runner.update(&obs.view());
    runner.swap(v2.clone(), SwapMode::AtStageBoundary).unwrap();
    assert!(!runner.has_pending_swap());
    runner.sample(4.0, 0.1, &obs.view(), &mut params).unwrap();
    assert!(params
        .weights
        .row(wbmpc_core::ocp::TaskId(0))
        .iter()
        .all(|&w| w == 9.0));
}

#[test]
fn plans_are_send_and_sync_and_runners_can_move_to_the_control_thread() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>() {}
    send_sync::<Plan>();
    send_sync::<ScriptError>();
    send::<PlanRunner>();
    send::<BehaviourEngine>();
}

#[test]
fn odd_measurements_never_panic() {
    let plan = Arc::new(compile_ok("door.rhai", DOOR));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(21);
    let mut obs = observation(0.0, &robot);
    for (i, v) in [f64::NAN, f64::INFINITY, -1e300, 0.0].iter().enumerate() {
        obs.t = i as f64;
        obs.x.fill(*v);
        obs.world_joints = vec![("door/hinge".into(), *v)];
        obs.world_from_ee.translation.vector.x = *v;
        let _ = runner.update(&obs.view());
        runner.sample(obs.t, 0.1, &obs.view(), &mut params).unwrap();
    }
    // a state vector that is too short is read as zeros past its end
    obs.x = dvec(&[1.0, 2.0]);
    obs.t = 10.0;
    let _ = runner.update(&obs.view());
    runner.sample(obs.t, 0.1, &obs.view(), &mut params).unwrap();
}

#[test]
fn abort_when_ends_the_behaviour_as_failed_once_it_holds() {
    let plan = Arc::new(compile_ok(
        "abort_when.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"push\", #{ tasks: [ee_pose(hold())], duration: 5, abort_when: joint_above(\"door/hinge\", 0.3) });\nb.stage(\"next\", #{ tasks: [ee_pose(hold())] });\nb\n",
    ));
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut obs = observation(0.0, &robot);
    obs.world_joints = vec![("door/hinge".into(), 0.1)];
    assert_eq!(runner.update(&obs.view()).len(), 1, "the stage starts");
    obs.t = 1.0;
    assert!(runner.update(&obs.view()).is_empty(), "0.1 rad: goes on");
    obs.t = 1.5;
    obs.world_joints = vec![("door/hinge".into(), 0.4)];
    assert_eq!(
        runner.update(&obs.view()),
        vec![
            StageEvent::Aborted {
                stage: "push".into(),
                t: 1.5
            },
            StageEvent::StageEnded {
                stage: "push".into(),
                t: 1.5
            },
            StageEvent::BehaviourFinished { t: 1.5, ok: false }
        ]
    );
    assert_eq!(runner.finished(), Some(false));
    // a misspelt value is refused at its key
    let (_, e) = compile_err(
        "bad.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"push\", #{ tasks: [ee_pose(hold())], duration: 5, abort_when: 3 });\nb\n",
    );
    assert!(e.contains("abort_when"), "{e}");
}
