//! Snapshot tests of error messages: each bad script gives exactly this text, pointing at the line.
use crate::common::*;
use wbmpc_behaviour::*;

fn check(name: &str, text: &str, expected_after_path: &str) {
    let (path, msg) = compile_err(name, text);
    assert_eq!(msg, format!("{}{expected_after_path}", path.display()));
}

#[test]
fn syntax_error() {
    check(
        "syntax.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1.0, tasks: [ee_pose(hold()] });\nb\n",
        ":2:54: Expecting ',' to separate the arguments to function call 'ee_pose'",
    );
}

#[test]
fn typo_in_a_stage_key_points_at_the_key() {
    check(
        "typo.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{\n    tasks: [ee_pose(hold())],\n    duraton: 2,\n});\nb\n",
        ":4:5: unknown key 'duraton' in stage 'a' (did you mean 'duration'?)",
    );
}

#[test]
fn unknown_frame() {
    check(
        "frame.rhai",
        "const H = frame(\"door/handel\");\nlet b = behaviour(\"x\");\nb\n",
        ":1:11: unknown frame 'door/handel' (did you mean 'door/handle'?)",
    );
}

#[test]
fn nan_and_negative_weights() {
    check(
        "nan.rhai",
        "let b = behaviour(\"x\");\nlet w = 0.0 / 0.0;\nb.stage(\"a\", #{ duration: 1.0, tasks: [ee_pose(hold()).weight(w)] });\nb\n",
        ":3:56: weight of task 'ee_pose' is NaN: it must be finite and >= 0",
    );
    check(
        "neg.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [base_position(hold()).weight(-5)] });\nb\n",
        ":2:60: weight of task 'base_position' is -5: it must be finite and >= 0",
    );
}

#[test]
fn endless_loop_is_stopped_by_the_operation_budget() {
    check(
        "loop.rhai",
        "let x = 0;\nloop { x += 1; }\n",
        ":2:8: script stopped after 2000000 operations (its budget): an endless loop?",
    );
}

#[test]
fn endless_loop_is_stopped_by_the_wall_clock_budget() {
    let dir = temp_dir("wall");
    let p = write(&dir, "slow.rhai", "let x = 0;\nwhile true { x += 1; }\n");
    let mut c = ctx();
    c.limits.max_operations = 0; // unlimited operations: only the clock stops it
    c.limits.max_wall_clock = std::time::Duration::from_millis(200);
    let t0 = std::time::Instant::now();
    let e = BehaviourEngine::new(c).compile_file(&p).unwrap_err();
    assert!(
        t0.elapsed().as_secs_f64() < 2.0,
        "stopped after {:?}",
        t0.elapsed()
    );
    assert_eq!(e.kind, ScriptErrorKind::Budget);
    // where the clock catches the loop varies: the line is fixed, the column is somewhere in it
    let msg = e.to_string();
    let prefix = format!("{}:2:", p.display());
    assert!(msg.starts_with(&prefix), "{msg}");
    assert!(
        msg.ends_with(": script stopped after its wall-clock budget of 0.2 s: an endless loop?"),
        "{msg}"
    );
}

#[test]
fn endless_loop_inside_a_library_points_at_the_call() {
    let dir = temp_dir("liblo");
    write(&dir, "spin.rhai", "fn forever() {\n    loop { }\n}\n");
    let p = write(
        &dir,
        "main.rhai",
        "import \"spin\" as spin;\nspin::forever();\n",
    );
    let e = engine().compile_file(&p).unwrap_err();
    assert_eq!(e.kind, ScriptErrorKind::Budget);
    assert_eq!(
        e.to_string(),
        format!(
            "{}:2:7: script stopped after 2000000 operations (its budget): an endless loop?",
            p.display()
        )
    );
}

#[test]
fn missing_import() {
    let (path, msg) = compile_err(
        "missing.rhai",
        "let b = behaviour(\"x\");\nimport \"door_tool\" as door;\nb\n",
    );
    let dir = path.parent().unwrap();
    assert_eq!(
        msg,
        format!(
            "{}:2:1: cannot find library \"door_tool\" (searched {}, {})",
            path.display(),
            dir.display(),
            root().join("stdlib").display()
        )
    );
}

/// A search folder that does not exist (a missing stdlib, a mistyped --lib-path) is named in the error, so the
/// user sees why the library was not found.
#[test]
fn missing_import_names_the_search_folders_that_do_not_exist() {
    let dir = temp_dir("missing_root");
    let p = write(
        &dir,
        "b.rhai",
        "import \"arm\" as arm;\nlet b = behaviour(\"x\");\nb\n",
    );
    let gone = dir.join("no_such_stdlib");
    let file = write(&dir, "not_a_folder", "");
    let err = BehaviourEngine::new(ctx_with(vec![gone.clone(), file.clone(), gone.clone()]))
        .compile_file(&p)
        .unwrap_err()
        .to_string();
    assert_eq!(
        err,
        format!(
            "{}:1:1: cannot find library \"arm\" (searched {}; these search folders do not exist or are not folders: {}, {})",
            p.display(),
            dir.canonicalize().unwrap().display(),
            gone.display(),
            file.display()
        )
    );
}

#[test]
fn escaping_imports() {
    check(
        "escape.rhai",
        "import \"../secrets\" as s;\nlet b = behaviour(\"x\");\nb\n",
        ":1:1: import \"../secrets\" escapes the search path: use a plain library name such as \"door_tools\" (no '..', no absolute path)",
    );
    check(
        "absolute.rhai",
        "// absolute paths are refused too\nimport \"/etc/hostname\" as s;\nlet b = behaviour(\"x\");\nb\n",
        ":2:1: import \"/etc/hostname\" escapes the search path: use a plain library name such as \"door_tools\" (no '..', no absolute path)",
    );
}

#[cfg(unix)]
#[test]
fn a_symlink_out_of_the_search_path_is_refused() {
    let outside = temp_dir("outside");
    let secret = write(&outside, "secret.rhai", "fn f() { 1 }\n");
    let dir = temp_dir("symlink");
    std::os::unix::fs::symlink(&secret, dir.join("lib.rhai")).unwrap();
    let p = write(
        &dir,
        "main.rhai",
        "import \"lib\" as l;\nlet b = behaviour(\"x\");\nb\n",
    );
    let e = engine().compile_file(&p).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "{}:1:1: import \"lib\" escapes the search path: {} leads to {} outside {}",
            p.display(),
            dir.join("lib.rhai").display(),
            secret.display(),
            dir.display()
        )
    );
}

#[test]
fn empty_stage_list() {
    check("empty.rhai", "let b = behaviour(\"nothing\");\nb\n", ":1:9: behaviour 'nothing' has no stages: add one with b.stage(\"name\", #{ duration: 5.0, tasks: [...] })");
}

#[test]
fn overlapping_gapped_and_non_monotonic_stage_times() {
    let head =
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 5, tasks: [ee_pose(hold())] });\n";
    check(
        "overlap.rhai",
        &format!("{head}b.stage(\"b\", #{{\n    start: 4.0, duration: 1, tasks: [ee_pose(hold())] }});\nb\n"),
        ":4:5: stage 'b' starts at 4 s, but stage 'a' runs until 5 s (overlap): shorten 'a' or start 'b' later",
    );
    check(
        "gap.rhai",
        &format!("{head}b.stage(\"b\", #{{ start: 6, tasks: [ee_pose(hold())] }});\nb\n"),
        ":3:17: stage 'b' starts at 6 s, but stage 'a' ends at 5 s: nothing runs in between; lengthen 'a' or start 'b' at 5",
    );
    check(
        "backwards.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ tasks: [ee_pose(hold())] });\nb.stage(\"b\", #{ start: 3, tasks: [ee_pose(hold())] });\nb.stage(\"c\", #{ start: 2, tasks: [ee_pose(hold())] });\nb\n",
        ":4:17: stage 'c' starts at 2 s, not after stage 'b' which starts at 3 s: stage times must increase",
    );
}

#[test]
fn keypoint_out_of_reach() {
    check(
        "reach.rhai",
        "let b = behaviour(\"x\");\nlet high = pose(vec3(1.0, 0.0, 2.5));\nb.stage(\"a\", #{ duration: 3, tasks: [\n    ee_position(line_to(high, 2.0))] });\nb\n",
        ":4:5: keypoint (1.000, 0.000, 2.500) at 2 s in stage 'a' is out of reach: 1.767 m above the shoulder (at 0.733 m); the arm reaches 1.091 m",
    );
    // horizontally: the base is held at the origin while the EE target is 3 m away
    check(
        "far.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 3, tasks: [\n    ee_position(vec3(3.0, 0, 0.7)),\n    base_position(hold(vec2(0, 0)))] });\nb\n",
        ":3:5: keypoint (3.000, 0.000, 0.700) at 0 s in stage 'a' is out of reach: 3.000 m from the base reference (0.000, 0.000); the arm reaches 1.091 m there",
    );
    // under the floor (a sign slip): not a place the EE can go
    check(
        "floor.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 3, tasks: [\n    ee_position(vec3(0.8, 0, -0.2))] });\nb\n",
        ":3:5: keypoint (0.800, 0.000, -0.200) at 0 s in stage 'a' is below the floor (z = 0): the EE cannot go there",
    );
}

#[test]
fn end_when_needs_a_timeout_and_conditions_need_their_task() {
    check(
        "end_when.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ tasks: [ee_pose(hold())],\n    end_when: joint_above(\"door/hinge\", 1.0) });\nb.stage(\"b\", #{ tasks: [ee_pose(hold())] });\nb\n",
        ":3:5: stage 'a' ends on a condition: add timeout: <seconds>",
    );
    check(
        "eecond.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ tasks: [base_position(hold())],\n    end_when: ee_error_below(0.01), timeout: 5 });\nb\n",
        ":3:5: ee_error_below (an ee_pose or ee_position task) needs stage 'a' to have a matching task",
    );
    check(
        "joint.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ tasks: [ee_pose(hold())], end_when: joint_above(\"door/hinje\", 1.0), timeout: 5 });\nb\n",
        ":2:53: unknown world joint 'door/hinje' (did you mean 'door/hinge'?)",
    );
    check(
        "contact.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ tasks: [ee_pose(hold())], end_when: contact(\"base_link\", \"door/lef\"), timeout: 5 });\nb\n",
        ":2:53: contact: unknown body 'door/lef' (did you mean 'door/leaf'?)",
    );
}

#[test]
fn eval_is_disabled_and_variables_are_strict() {
    check(
        "eval.rhai",
        "eval(\"1 + 1\");\n",
        ":1:1: reserved keyword 'eval' is disabled",
    );
    check("strict.rhai", "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_pose(hld())] });\nb\n", ":2:46: no function hld () (did you mean 'hold'?)");
    check("undeclared.rhai", "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: dur, tasks: [ee_pose(hold())] });\nb\n", ":2:27: Undefined variable: dur");
}

#[test]
fn wrong_types_and_values_name_the_key() {
    check(
        "tasks.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{\n    duration: 1,\n    tasks: ee_pose(hold()) });\nb\n",
        ":4:5: stage 'a': tasks must be an array of tasks, got Task",
    );
    check(
        "dur.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ tasks: [ee_pose(hold())],\n    duration: -1 });\nb\n",
        ":3:5: stage 'a': duration is -1: it must be > 0",
    );
    check("pose.rhai", "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_pose(vec3(1, 0, 1))] });\nb\n", ":2:38: ee_pose: start value must be a Pose (use pose(position, rotation)), got a Vec3");
    check("posture.rhai", "let t = posture([0, 0, 0]);\n", ":1:9: posture has 3 joint angles; the arm has 7 (panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7)");
}

#[test]
fn unknown_obstacle_in_allow_contact() {
    check(
        "contact.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_pose(hold())],\n    allow_contact: [\"door/lead\"] });\nb\n",
        ":3:5: stage 'a': unknown obstacle 'door/lead' (did you mean 'door/leaf'?)",
    );
}

#[test]
fn reject_disturbances_must_be_a_bool() {
    check(
        "reject.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_pose(hold())],\n    reject_disturbances: 1 });\nb\n",
        ":3:5: stage 'a': reject_disturbances must be true or false, got int",
    );
}

#[test]
fn a_script_must_return_its_behaviour() {
    check("noreturn.rhai", "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_pose(hold())] });\n", ": the script must end with its behaviour (e.g. `b` on the last line); it returned () (nothing)");
}

#[test]
fn previous_needs_a_previous_stage_with_the_task() {
    check(
        "prev.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_pose(hold())] });\nb.stage(\"b\", #{ duration: 1, tasks: [base_position(previous())] });\nb\n",
        ":3:38: task 'base_position' uses previous(), but stage 'a' before it has no task 'base_position'",
    );
}

#[test]
fn q_is_fixed_per_task_over_the_run() {
    check(
        "q.rhai",
        "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [ee_position(hold()).q(10)] });\nb.stage(\"b\", #{ duration: 1, tasks: [ee_position(hold()).q(5)] });\nb\n",
        ":3:38: task 'ee_position' has Q [5.0, 5.0, 5.0] here but [10.0, 10.0, 10.0] in stage 'a': Q is fixed for a run (change the weight instead)",
    );
}

#[test]
fn no_error_panics_on_odd_input() {
    // a grab bag of nonsense: each must come back as an error, never a panic
    for text in [
        "", "b", "behaviour(\"\")", "let b = behaviour(\"x\"); b.stage(\"\", #{}); b", "let b = behaviour(\"x\"); b.stage(\"a\", #{ tasks: [] }); b",
        "let b = behaviour(\"x\"); b.stage(\"a\", #{ tasks: [1] }); b", "vec3(1, 2)", "vec3(\"a\", 1, 2)", "line_to(pose(vec3(0,0,0)), 0)",
        "rot_axis_angle(vec3(0, 0, 0), 1)", "wheel_velocity([1, 2, 3])", "posture(\"sit\")", "all([])", "let b = behaviour(\"x\"); b.stage(\"a\", #{ tasks: [ee_pose(hold())], start: grasped() }); b",
        "let b = behaviour(\"x\"); b.stage(\"a\", #{ tasks: [ee_pose(hold())], on_end: 3 }); b", "let s = \"x\"; loop { s += s; }", "let a = []; loop { a.push(1); }",
        "fn f(x) { f(x + 1) } f(0)",
    ] {
        let dir = temp_dir("odd");
        let p = write(&dir, "odd.rhai", text);
        let r = engine().compile_file(&p);
        assert!(r.is_err(), "{text:?} compiled");
        let e = r.unwrap_err();
        assert!(e.to_string().starts_with(&p.display().to_string()), "{e}");
    }
}
