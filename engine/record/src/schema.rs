//! Topic and schema names of a wbmpc recording, and their JSON schemas. `/tf` and `/diagnostics` use the
//! Foxglove schemas (`foxglove.FrameTransforms`, `foxglove.Log`) so Foxglove's 3-D and Log panels read them
//! as they are; the rest are wbmpc's own (`wbmpc.*`), plain JSON that the Plot and Raw Messages panels show.
use serde_json::{json, Value};

pub const JOINT_STATES: &str = "/robot/joint_states";
pub const TRACKING: &str = "/robot/tracking";
pub const TF: &str = "/tf";
pub const MPC_SOLUTION: &str = "/mpc/solution";
pub const MPC_WEIGHTS: &str = "/mpc/weights";
pub const MPC_TASK_COSTS: &str = "/mpc/task_costs";
pub const STAGE: &str = "/behaviour/stage";
pub const DIAGNOSTICS: &str = "/diagnostics";
pub const CAMERA: &str = "/camera/chase";
pub const RUN_INFO: &str = "/run/info";
pub const RUN_SUMMARY: &str = "/run/summary";

/// Channels written once per recorded tick.
pub const PER_TICK: [&str; 7] = [
    JOINT_STATES,
    TRACKING,
    TF,
    MPC_SOLUTION,
    MPC_WEIGHTS,
    MPC_TASK_COSTS,
    STAGE,
];

pub const FRAME_TRANSFORMS: &str = "foxglove.FrameTransforms";
pub const LOG: &str = "foxglove.Log";
pub const COMPRESSED_IMAGE: &str = "foxglove.CompressedImage";

/// foxglove.Log levels
pub const LOG_INFO: u8 = 2;
pub const LOG_WARNING: u8 = 3;
pub const LOG_ERROR: u8 = 4;

/// (topic, schema name, JSON schema) of every channel, in the order they are registered.
pub fn channels() -> Vec<(&'static str, &'static str, Value)> {
    vec![
        (RUN_INFO, "wbmpc.RunInfo", run_info()),
        (JOINT_STATES, "wbmpc.JointStates", joint_states()),
        (TRACKING, "wbmpc.Tracking", tracking()),
        (TF, FRAME_TRANSFORMS, frame_transforms()),
        (MPC_SOLUTION, "wbmpc.MpcSolution", mpc_solution()),
        (MPC_WEIGHTS, "wbmpc.Weights", weights()),
        (MPC_TASK_COSTS, "wbmpc.TaskCosts", task_costs()),
        (STAGE, "wbmpc.Stage", stage()),
        (DIAGNOSTICS, LOG, log()),
        (CAMERA, COMPRESSED_IMAGE, compressed_image()),
        (RUN_SUMMARY, "wbmpc.RunSummary", run_summary()),
    ]
}

fn time() -> Value {
    json!({
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        }
    })
}

fn numbers(description: &str) -> Value {
    json!({"type": "array", "items": {"type": ["number", "null"]}, "description": description})
}

fn strings(description: &str) -> Value {
    json!({"type": "array", "items": {"type": "string"}, "description": description})
}

fn vector3(title: &str, description: &str) -> Value {
    json!({
        "title": title,
        "description": description,
        "type": "object",
        "properties": {
            "x": {"type": "number", "description": "x coordinate length"},
            "y": {"type": "number", "description": "y coordinate length"},
            "z": {"type": "number", "description": "z coordinate length"}
        }
    })
}

/// The published foxglove.FrameTransforms JSON schema (same fields, types and titles).
pub fn frame_transforms() -> Value {
    let mut ts = time();
    ts["description"] = json!("Timestamp of transform");
    json!({
        "title": FRAME_TRANSFORMS,
        "description": "An array of FrameTransform messages",
        "type": "object",
        "properties": {
            "transforms": {
                "type": "array",
                "description": "Array of transforms",
                "items": {
                    "title": "foxglove.FrameTransform",
                    "description": "A transform between two reference frames in 3D space",
                    "type": "object",
                    "properties": {
                        "timestamp": ts,
                        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
                        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
                        "translation": vector3("foxglove.Vector3", "Translation component of the transform"),
                        "rotation": {
                            "title": "foxglove.Quaternion",
                            "description": "Rotation component of the transform",
                            "type": "object",
                            "properties": {
                                "x": {"type": "number", "description": "x value"},
                                "y": {"type": "number", "description": "y value"},
                                "z": {"type": "number", "description": "z value"},
                                "w": {"type": "number", "description": "w value"}
                            }
                        }
                    }
                }
            }
        }
    })
}

/// The published foxglove.Log JSON schema.
pub fn log() -> Value {
    let mut ts = time();
    ts["description"] = json!("Timestamp of log message");
    let levels: Vec<Value> = ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]
        .iter()
        .enumerate()
        .map(|(i, t)| json!({"title": t, "const": i}))
        .collect();
    json!({
        "title": LOG,
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": ts,
            "level": {"title": "foxglove.LogLevel", "description": "Log level", "oneOf": levels},
            "message": {"type": "string", "description": "Log message"},
            "name": {"type": "string", "description": "Process or node name"},
            "file": {"type": "string", "description": "Filename"},
            "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}
        }
    })
}

/// The published foxglove.CompressedImage JSON schema (with frame_id, as in current Foxglove schemas).
pub fn compressed_image() -> Value {
    let mut ts = time();
    ts["description"] = json!("Timestamp of image");
    json!({
        "title": COMPRESSED_IMAGE,
        "description": "A compressed image",
        "type": "object",
        "properties": {
            "timestamp": ts,
            "frame_id": {"type": "string", "description": "Frame of reference for the image"},
            "data": {"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
            "format": {"type": "string", "description": "Image format"}
        }
    })
}

fn object(title: &str, description: &str, props: Value) -> Value {
    let mut p = props;
    p["timestamp"] = time();
    p["tick"] = json!({"type": "integer", "minimum": 0, "description": "tick index since the start of the run"});
    p["t"] = json!({"type": "number", "description": "simulation time, s"});
    json!({"title": title, "description": description, "type": "object", "properties": p})
}

fn joint_states() -> Value {
    object(
        "wbmpc.JointStates",
        "Measured whole-body state and the command sent in this tick",
        json!({
            "name": strings("state entries: x, y, theta, then the arm joints"),
            "position": numbers("measured state (m, m, rad, rad...)"),
            "command_name": strings("control entries"),
            "command": numbers("control u applied this tick (rad/s or m/s)"),
            "world_joint_name": strings("world joints, e.g. door/hinge"),
            "world_joint_position": numbers("world joint angles, rad")
        }),
    )
}

fn tracking() -> Value {
    object(
        "wbmpc.Tracking",
        "EE position and reference (world frame), manipulability, base speed, clearance",
        json!({
            "ee_position": vector3("wbmpc.Vector3", "world_from_ee translation, m"),
            "ee_reference": vector3("wbmpc.Vector3", "EE position reference at knot 0, m (absent without an EE task)"),
            "base_reference": {
                "type": "object",
                "description": "base (x, y) reference at knot 0, m (absent without a weighted base task)",
                "properties": {"x": {"type": "number"}, "y": {"type": "number"}}
            },
            "manipulability": {"type": "number"},
            "base_speed_mps": {"type": "number"},
            "clearance_m": {"type": ["number", "null"], "description": "null: no obstacles"}
        }),
    )
}

fn mpc_solution() -> Value {
    object(
        "wbmpc.MpcSolution",
        "One RTI tick: QP status, controller mode, iterations, solve time, predicted horizon",
        json!({
            "status": {"type": "string"},
            "mode": {"type": "string", "description": "tracking, holding, stopping, stopped"},
            "qp_iterations": {"type": "integer", "minimum": 0},
            "solve_ms": {"type": "number"},
            "lm_damping": {"type": "number", "minimum": 0, "description": "Levenberg-Marquardt term of the next linearisation (adaptive)"},
            "knot_dt_s": {"type": "number"},
            "predicted_x": {"type": "array", "items": numbers("x_k"), "description": "predicted states x_0..x_N"},
            "predicted_ee": {"type": "array", "items": numbers("[x, y, z]"), "description": "EE positions of the predicted states, world frame"}
        }),
    )
}

fn weights() -> Value {
    object(
        "wbmpc.Weights",
        "The weight matrix W[task, knot] of this tick",
        json!({
            "tasks": strings("task names, one row each"),
            "n_knots": {"type": "integer"},
            "w": {"type": "array", "items": numbers("W[i, 0..N]")},
            "w0": numbers("W[i, 0] of every task (for plots)")
        }),
    )
}

fn task_costs() -> Value {
    object(
        "wbmpc.TaskCosts",
        "Cost of every task over the horizon",
        json!({"tasks": strings("task names"), "cost": numbers("cost per task")}),
    )
}

fn stage() -> Value {
    object(
        "wbmpc.Stage",
        "The active behaviour stage and plan version",
        json!({"stage": {"type": "string"}, "plan_version": {"type": "string"}}),
    )
}

fn run_info() -> Value {
    json!({
        "title": "wbmpc.RunInfo",
        "description": "What the run is: robot, names of states, controls and tasks, horizon",
        "type": "object",
        "properties": {
            "robot": {"type": "string"},
            "behaviour": {"type": "string"},
            "sim": {"type": "string"},
            "world": {"type": "string"},
            "tick_s": {"type": "number"},
            "knot_dt_s": {"type": "number"},
            "n_knots": {"type": "integer"},
            "state_names": strings(""),
            "control_names": strings(""),
            "task_names": strings("")
        }
    })
}

fn run_summary() -> Value {
    json!({
        "title": "wbmpc.RunSummary",
        "description": "The run's metrics (as in metrics.json) and the recorder's own counts",
        "type": "object",
        "properties": {
            "metrics": {"type": "object"},
            "recorder": {
                "type": "object",
                "properties": {
                    "ticks_offered": {"type": "integer"},
                    "ticks_recorded": {"type": "integer"},
                    "ticks_dropped": {"type": "integer"},
                    "diagnostics_dropped": {"type": "integer"}
                }
            }
        }
    })
}
