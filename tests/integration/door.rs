//! The headline: `behaviours/door.rhai` opens the self-closing door and drives through it in pybullet, judged by
//! the door metrics of `metrics.json` (base fully through, door closed afterwards, no unintended contact, no joint
//! limit violated, within 60 s); the metrics themselves fail a run that does not go through.
use crate::common::{fresh_dir, metrics_of, output_text, panda, root, wbmpc};
use serde_json::Value;

/// Every door criterion, each with its own message.
fn assert_door_success(m: &Value, text: &str) {
    let d = &m["door"];
    let summary = format!(
        "door metrics (timeline left out): {}\n{text}",
        serde_json::to_string_pretty(&{
            let mut d = d.clone();
            d["timeline"] = Value::Null;
            d
        })
        .unwrap()
    );
    assert_eq!(m["end_reason"], "finished", "{summary}");
    assert_eq!(d["behaviour_finished"], true, "{summary}");
    assert_eq!(d["far_side"], true, "base not fully through: {summary}");
    assert!(
        d["base_beyond_wall_m"].as_f64().unwrap() > 0.05,
        "{summary}"
    );
    assert_eq!(
        d["closed_after"], true,
        "door not closed at the end: {summary}"
    );
    assert!(
        d["door_angle_max_rad"].as_f64().unwrap() > 1.2,
        "the door was never held wide open: {summary}"
    );
    assert_eq!(
        d["unintended_contacts"].as_array().unwrap().len(),
        0,
        "{summary}"
    );
    assert_eq!(d["joint_limits_ok"], true, "{summary}");
    assert!(
        m["joint_limit_violation_max"].as_f64().unwrap() < 1e-3,
        "{summary}"
    );
    assert_eq!(d["within_time"], true, "{summary}");
    assert!(m["duration_s"].as_f64().unwrap() <= 60.0, "{summary}");
    assert_eq!(d["success"], true, "{summary}");
    // the stages of Table II ran in order (exit split into exit, close, retract)
    let names: Vec<&str> = m["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["grasp", "open", "block", "release", "exit", "close", "retract"],
        "{summary}"
    );
    // the handle was grasped, and the base did block the door while the EE changed sides
    let intended = d["intended_contacts"].as_array().unwrap();
    let touched = |stage: &str, other: &str, base: bool| {
        intended.iter().any(|c| {
            let link = c["robot_link"].as_str().unwrap();
            c["stage"] == stage
                && c["other"] == other
                && (link.contains("wheel") || link == "base_link") == base
        })
    };
    assert!(
        touched("open", "door/handle", false),
        "the gripper never held the handle while opening: {summary}"
    );
    assert!(
        touched("release", "door/leaf", true),
        "the leaf never rested on the base during release: {summary}"
    );
    assert!(
        touched("exit", "door/leaf", false),
        "the EE did not hold the leaf during exit: {summary}"
    );
}

/// Run the door behaviour in pybullet on a copy of the door world edited by `edit` (the world named
/// `name`), with `extra` arguments; returns the metrics and the command's output.
fn run_door_in_edited_world(
    name: &str,
    edit: impl Fn(&str) -> String,
    extra: &[&str],
) -> (Value, String) {
    let text = std::fs::read_to_string(root().join("sim/worlds/door.toml")).unwrap();
    let edited = edit(&text).replace("name = \"door\"", &format!("name = \"{name}\""));
    assert_ne!(edited, text);
    let dir = fresh_dir("door", name);
    std::fs::create_dir_all(&dir).unwrap();
    let world = dir.join(format!("{name}.toml"));
    std::fs::write(&world, edited).unwrap();
    let mut args = vec![
        "run",
        "behaviours/door.rhai",
        "--sim",
        "pybullet",
        "--world",
        world.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (m, out) = metrics_of(&args, &dir);
    assert_eq!(m["world"], name);
    (m, out)
}

#[test]
fn door_opened_traversed_and_closed_in_pybullet() {
    let dir = fresh_dir("door", "pybullet");
    let (m, text) = metrics_of(
        &[
            "run",
            "behaviours/door.rhai",
            "--sim",
            "pybullet",
            "--world",
            "door",
        ],
        &dir,
    );
    assert_eq!(m["sim"], "pybullet");
    assert_eq!(m["world"], "door");
    assert_door_success(&m, &text);
    let timeline = m["door"]["timeline"].as_array().unwrap();
    assert!(timeline.len() > 100, "one entry every 0.25 s");
    // the base is not driven at its wheel limit for long: 104-189 ticks in the 5 runs of `experiment door`
    // (mostly the turn at the start of block); 421 before the behaviour kept the arm near its ready posture (arm::centre), when
    // the arm's reach in exit was bought by turning the base back and forth
    let limit = m["base_limit_ticks"].as_u64().unwrap();
    assert!(
        limit <= 250,
        "{limit} ticks with a wheel at its limit: {text}"
    );
}

/// The keypoints come from the world's frames: the same behaviour goes through a door moved 5 cm along the
/// wall and 3 cm toward the robot, turned by 2 degrees, from a perturbed start.
#[test]
fn door_moved_in_the_world_file_still_works() {
    let (m, text) = run_door_in_edited_world(
        "door-moved",
        |t| {
            t.replace("hinge_xy_m = [1.5, -0.49]", "hinge_xy_m = [1.47, -0.44]")
                .replace(
                    "closed_yaw_rad = 1.5707963267948966",
                    "closed_yaw_rad = 1.6056",
                )
        },
        &["--start=0.02,-0.03,0.03"],
    );
    assert_door_success(&m, &text);
}

/// A run that never opens the door is not a door success, and says why.
#[test]
fn door_metrics_fail_a_run_that_stays_in_front() {
    let dir = fresh_dir("door", "reach");
    let (m, text) = metrics_of(
        &[
            "run",
            "reach",
            "--world",
            "door",
            "--target",
            "0.8,0.3,0.8",
            "--reach-s",
            "2",
        ],
        &dir,
    );
    // the reach itself works, but success means the task: the door check fails the run
    assert_eq!(m["end_reason"], "finished", "{text}");
    assert!(
        m["ee_position_error_m"]["final"].as_f64().unwrap() < 0.02,
        "{text}"
    );
    assert_eq!(m["success"], false, "{text}");
    assert!(text.contains("the door check failed"), "{text}");
    let d = &m["door"];
    assert_eq!(d["success"], false);
    assert_eq!(d["far_side"], false);
    assert!(d["base_beyond_wall_m"].as_f64().unwrap() < -0.5);
    assert_eq!(d["closed_after"], true, "never opened");
    assert_eq!(d["opened_then_closed"], false);
    // worlds without a door have no door key
    let dir = fresh_dir("door", "empty");
    let (m, _) = metrics_of(
        &["run", "reach", "--world", "empty", "--reach-s", "1"],
        &dir,
    );
    assert!(m.get("door").is_none());
}

/// The stdlib's door_tools keypoints agree with the world's door geometry (engine/core/src/world/door.rs), for a door
/// opening counter-clockwise (the shipped world) and the same door hung to open clockwise.
#[test]
fn door_tools_keypoints_match_the_world_geometry() {
    use nalgebra::{Isometry3, Point2, Vector2, Vector3};
    use wbmpc_behaviour::{BehaviourEngine, Reference};
    use wbmpc_core::world::{World, WorldJoints};
    let script = r#"
import "door_tools" as door;
const HANDLE = frame("door/handle");
const HINGE = frame("door/hinge");
const LEAF = frame("door/leaf");
const DOORWAY = frame("door/doorway");
let s = door::open_sign(HINGE, HANDLE);
let b = behaviour("door_tools_check");
b.stage("handle", #{ duration: 1.0, tasks: [ee_pose(hold(door::handle_at(HINGE, HANDLE, s * 0.7)))] });
b.stage("other", #{ duration: 1.0, tasks: [ee_pose(hold(door::other_side(HINGE, HANDLE, LEAF, s * 0.7, 0.5, 0.0, 0.9)))] });
b.stage("polar", #{ duration: 1.0, tasks: [base_position(hold(door::polar(HINGE, HANDLE, s * 0.7, 0.6)))] });
b.stage("beside", #{ duration: 1.0, tasks: [base_position(hold(door::beside_leaf(HINGE, HANDLE, s * 0.7, 0.5, 0.3)))] });
b.stage("through", #{ duration: 1.0, tasks: [base_position(hold(door::through(DOORWAY, HINGE, HANDLE, 0.5, 0.1)))] });
const DOOR = door_geometry();
let side = if DOOR.hinge_side == "right" { 1.0 } else { -1.0 };
b.stage("geometry", #{ duration: 1.0, tasks: [ee_pose(hold(pose(vec3(DOOR.latch_edge_m, DOOR.handle_along_m, DOOR.doorway_width_m), rot_axis_angle(vec3(0, 0, 1), side * DOOR.open_sign))))] });
b
"#;
    let model = panda();
    let shipped = std::fs::read_to_string(root().join("sim/worlds/door.toml")).unwrap();
    let dir = fresh_dir("door", "tools");
    std::fs::create_dir_all(&dir).unwrap();
    for opens in ["ccw", "cw"] {
        let text = shipped.replace("opens = \"ccw\"", &format!("opens = \"{opens}\""));
        let world_path = dir.join(format!("door-{opens}.toml"));
        std::fs::write(&world_path, &text).unwrap();
        let world = World::load(&world_path).unwrap();
        let ctx = wbmpc_runtime::Project::at(root())
            .unwrap()
            .script_context(&model, &world, &[]);
        let plan = BehaviourEngine::new(ctx)
            .compile_source(&dir.join("check.rhai"), script)
            .unwrap_or_else(|e| panic!("{e}"));
        let pose_of = |i: usize| -> Isometry3<f64> {
            match &plan.stages()[i].tasks[0].reference {
                Reference::Pose(t) => t.start.unwrap(),
                other => panic!("{other:?}"),
            }
        };
        let point_of = |i: usize| -> Vector2<f64> {
            match &plan.stages()[i].tasks[0].reference {
                Reference::Position2(t) => t.start.unwrap(),
                other => panic!("{other:?}"),
            }
        };
        let mut at = WorldJoints::new();
        at.set("door/hinge", 0.7);
        let door = world.door.as_ref().unwrap();
        let leaf_index = world
            .shape_names()
            .iter()
            .position(|n| n == "door/leaf")
            .unwrap();
        let leaf = world.shapes_2d(&at)[leaf_index].clone();
        let dist = |p: Vector2<f64>| leaf.signed_distance(&Point2::from(p));
        // the handle frame at the opened angle
        let h = pose_of(0);
        let want = world.frame("door/handle", &at).unwrap();
        assert!(
            (h.translation.vector - want.translation.vector).norm() < 1e-9,
            "{opens}: {h} vs {want}"
        );
        assert!(h.rotation.angle_to(&want.rotation) < 1e-9, "{opens}");
        // on the face without the handle, approach axis at the leaf, x up
        let o = pose_of(1);
        assert!(
            dist(o.translation.vector.xy()).abs() < 1e-9,
            "{opens}: {}",
            dist(o.translation.vector.xy())
        );
        let z = o.rotation * Vector3::z();
        assert!(
            dist((o.translation.vector + z * 0.02).xy()) < 0.0,
            "{opens}: z points into the leaf"
        );
        assert!(
            (o.rotation * Vector3::x() - Vector3::z()).norm() < 1e-9,
            "{opens}"
        );
        let handle_side = want.translation.vector.xy();
        let face_side = o.translation.vector.xy();
        let hinge = world.frame("door/hinge", &at).unwrap();
        let normal = (hinge.rotation * Vector3::y()).xy();
        assert!(
            (handle_side - hinge.translation.vector.xy()).dot(&normal)
                * (face_side - hinge.translation.vector.xy()).dot(&normal)
                < 0.0,
            "{opens}: the other face is across the leaf from the handle"
        );
        // polar: on the leaf's swing face, 0.6 m from the hinge axis
        let p = point_of(2);
        assert!(((p - door.hinge_xy_m).norm() - 0.6).abs() < 1e-9);
        assert!(dist(p).abs() < 1e-9, "{opens}");
        // beside the leaf on the side it closes towards: 0.3 m from the hinge-axis plane
        assert!(
            (dist(point_of(3)) - (0.3 - door.thickness_m)).abs() < 1e-9,
            "{opens}"
        );
        // door_geometry(): the numbers of the world file; hinge side and opening sense agree (a door that
        // opens counter-clockwise, seen from its swing side, has its hinge on the right)
        let g = pose_of(5);
        let want = nalgebra::Vector3::new(
            door.gap_m + door.width_m,
            door.hinge_from_handle_position().x,
            door.doorway_width_m(),
        );
        assert!((g.translation.vector - want).norm() < 1e-12, "{opens}: {g}");
        assert!((g.rotation.angle() - 1.0).abs() < 1e-12, "{opens}: {g}");
        // through the doorway: the far side of the wall (the swing side's opposite)
        let t = point_of(4);
        let doorway = door.world_from_doorway();
        let rel = doorway.inverse() * nalgebra::Point3::new(t.x, t.y, 0.0);
        assert!(
            (rel.y - (-door.opens.sign() * 0.5)).abs() < 1e-9 && (rel.x - 0.1).abs() < 1e-9,
            "{opens}: {rel}"
        );
    }
    // a world without a door: the script is told so, at its line
    let empty = World::load(root().join("sim/worlds/empty.toml")).unwrap();
    let ctx = wbmpc_runtime::Project::at(root())
        .unwrap()
        .script_context(&model, &empty, &[]);
    let err = BehaviourEngine::new(ctx)
        .compile_source(
            &dir.join("no_door.rhai"),
            "const DOOR = door_geometry();\nbehaviour(\"x\")\n",
        )
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no_door.rhai:1") && err.contains("has no door"),
        "{err}"
    );
}

/// The door may start ajar (`door.initial_angle_rad`, here 5 degrees, the largest start angle of
/// `wbmpc experiment door`): its closer shuts it before the EE gets there, and the behaviour, which takes its
/// keypoints on the closed door, still grasps, opens and goes through.
#[test]
fn door_starting_ajar_still_works() {
    let (m, text) = run_door_in_edited_world(
        "door-ajar",
        |t| {
            t.replace(
                "initial_angle_rad = 0.0",
                &format!("initial_angle_rad = {}", 5f64.to_radians()),
            )
        },
        &["--no-record"],
    );
    let first = m["door"]["timeline"][0]["door_angle_rad"].as_f64().unwrap();
    assert!(
        (first - 5f64.to_radians()).abs() < 0.01,
        "the door starts ajar: {first} rad"
    );
    assert_door_success(&m, &text);
}

/// Doors other than the shipped one (`wbmpc experiment door --variant NAME`, the door world edited through
/// its geometry): a 0.8 m leaf (the leaf rests further open, so that the blocking base keeps off the wall), a
/// 0.9 m leaf (the standing point and heading taken from the handle's arc) and the whole scene turned by -135
/// degrees (the base heading crosses +-pi while it blocks and exits) are each traversed in pybullet, judged by
/// the same door criteria.
#[test]
fn door_variants_are_traversed_in_pybullet() {
    let dir = fresh_dir("door", "variants");
    let out = wbmpc()
        .args([
            "experiment",
            "door",
            "--variant",
            "width-0.80",
            "--variant",
            "width-0.90",
            "--variant",
            "scene-minus-135",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let text = output_text(&out);
    let m: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("door-variants/metrics.json"))
            .unwrap_or_else(|e| panic!("no door-variants/metrics.json ({e}): {text}")),
    )
    .unwrap();
    let runs = m["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3, "{text}");
    for (run, name) in runs
        .iter()
        .zip(["width-0.80", "width-0.90", "scene-minus-135"])
    {
        assert_eq!(run["variant"]["name"], name);
        assert_eq!(run["world"], format!("door-{name}"));
        assert_eq!(run["sim"], "pybullet");
        assert_door_success(run, &format!("variant {name}: {text}"));
    }
    assert!(out.status.success(), "{text}");
    // an unknown variant is bad input, named with the known ones, before anything runs
    let out = wbmpc()
        .args(["experiment", "door", "--variant", "narow", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("narow") && err.contains("width-0.80"), "{err}");
}
