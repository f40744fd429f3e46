//! Topic and schema names of a wbmpc recording and what each channel holds. The Foxglove channels
//! (`/tf`, `/tf_static`, `/joint_states`, `/world/scene`, `/mpc/plan`, `/diagnostics`, `/camera/chase`) use
//! the Foxglove schemas encoded as protobuf (the `foxglove` crate's), which Foxglove's 3-D, Log and Image
//! panels and Rerun's MCAP import decode; `/robot_description` is a ROS 2 `std_msgs/msg/String` in CDR
//! (the URDF, which Foxglove's 3-D panel and Rerun's MCAP importer turn into the robot); the rest are wbmpc's own (`wbmpc.*`), plain JSON that the Plot and
//! Raw Messages panels show.
use foxglove::Encode;
use serde_json::{json, Value};

/// The layout of a recording's channels. 1: every channel JSON (before the Foxglove protobuf channels,
/// `/robot_description` and the scene); 2: this one. Written in `/run/info` as `format`.
pub const RECORDING_FORMAT: u64 = 2;

pub const JOINT_STATES: &str = "/robot/joint_states";
pub const TRACKING: &str = "/robot/tracking";
pub const TF: &str = "/tf";
pub const TF_STATIC: &str = "/tf_static";
pub const FOXGLOVE_JOINT_STATES: &str = "/joint_states";
pub const ROBOT_DESCRIPTION: &str = "/robot_description";
pub const WORLD_SCENE: &str = "/world/scene";
pub const MPC_PLAN: &str = "/mpc/plan";
pub const MPC_SOLUTION: &str = "/mpc/solution";
pub const MPC_WEIGHTS: &str = "/mpc/weights";
pub const MPC_TASK_COSTS: &str = "/mpc/task_costs";
pub const STAGE: &str = "/behaviour/stage";
pub const DIAGNOSTICS: &str = "/diagnostics";
pub const CAMERA: &str = "/camera/chase";
pub const RUN_INFO: &str = "/run/info";
pub const RUN_SUMMARY: &str = "/run/summary";

/// Channels written once per recorded tick.
pub const PER_TICK: [&str; 9] = [
    JOINT_STATES,
    TRACKING,
    TF,
    FOXGLOVE_JOINT_STATES,
    MPC_PLAN,
    MPC_SOLUTION,
    MPC_WEIGHTS,
    MPC_TASK_COSTS,
    STAGE,
];

/// Channels written once, at the start (Foxglove's "latched" topics).
pub const AT_START: [&str; 4] = [RUN_INFO, ROBOT_DESCRIPTION, TF_STATIC, WORLD_SCENE];

pub const FRAME_TRANSFORMS: &str = "foxglove.FrameTransforms";
pub const LOG: &str = "foxglove.Log";
pub const COMPRESSED_IMAGE: &str = "foxglove.CompressedImage";
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";
pub const FOXGLOVE_JOINT_STATES_SCHEMA: &str = "foxglove.JointStates";
/// the schema of a `.../robot_description` topic that Foxglove's 3-D panel and Rerun's MCAP importer
/// both read (Rerun: only in ROS 2's CDR encoding)
pub const STD_STRING: &str = "std_msgs/msg/String";

/// foxglove.Log levels
pub const LOG_INFO: u8 = 2;
pub const LOG_WARNING: u8 = 3;
pub const LOG_ERROR: u8 = 4;

/// One channel: its topic, schema (name, encoding, data) and message encoding.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelSpec {
    pub topic: &'static str,
    pub schema_name: String,
    /// "jsonschema" or "protobuf" (a serialized FileDescriptorSet)
    pub schema_encoding: String,
    pub schema_data: Vec<u8>,
    /// "json" or "protobuf"
    pub message_encoding: String,
}

fn json_channel(topic: &'static str, name: &str, schema: Value) -> ChannelSpec {
    ChannelSpec {
        topic,
        schema_name: name.to_string(),
        schema_encoding: "jsonschema".into(),
        schema_data: serde_json::to_vec(&schema).unwrap_or_default(),
        message_encoding: "json".into(),
    }
}

/// A channel of a Foxglove schema, protobuf-encoded (the schema from the `foxglove` crate).
fn foxglove_channel<T: Encode>(topic: &'static str) -> ChannelSpec {
    let schema = T::get_schema().expect("every foxglove message type has a schema");
    ChannelSpec {
        topic,
        schema_name: schema.name,
        schema_encoding: schema.encoding,
        schema_data: schema.data.into_owned(),
        message_encoding: T::get_message_encoding(),
    }
}

/// Every channel of a recording, in the order they are registered.
pub fn channels() -> Vec<ChannelSpec> {
    use foxglove::messages as fx;
    vec![
        json_channel(RUN_INFO, "wbmpc.RunInfo", run_info()),
        ChannelSpec {
            topic: ROBOT_DESCRIPTION,
            schema_name: STD_STRING.into(),
            schema_encoding: "ros2msg".into(),
            schema_data: b"string data".to_vec(),
            message_encoding: "cdr".into(),
        },
        foxglove_channel::<fx::FrameTransforms>(TF_STATIC),
        foxglove_channel::<fx::SceneUpdate>(WORLD_SCENE),
        json_channel(JOINT_STATES, "wbmpc.JointStates", joint_states()),
        json_channel(TRACKING, "wbmpc.Tracking", tracking()),
        foxglove_channel::<fx::FrameTransforms>(TF),
        foxglove_channel::<fx::JointStates>(FOXGLOVE_JOINT_STATES),
        foxglove_channel::<fx::SceneUpdate>(MPC_PLAN),
        json_channel(MPC_SOLUTION, "wbmpc.MpcSolution", mpc_solution()),
        json_channel(MPC_WEIGHTS, "wbmpc.Weights", weights()),
        json_channel(MPC_TASK_COSTS, "wbmpc.TaskCosts", task_costs()),
        json_channel(STAGE, "wbmpc.Stage", stage()),
        foxglove_channel::<fx::Log>(DIAGNOSTICS),
        foxglove_channel::<fx::CompressedImage>(CAMERA),
        json_channel(RUN_SUMMARY, "wbmpc.RunSummary", run_summary()),
    ]
}

/// A ROS 2 `std_msgs/msg/String` in CDR (little endian): the encapsulation header, the length with the
/// terminating NUL, the bytes, the NUL.
pub fn cdr_string(text: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(text.len() + 9);
    out.extend_from_slice(&[0, 1, 0, 0]);
    out.extend_from_slice(&(text.len() as u32 + 1).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out.push(0);
    out
}

/// The text of a CDR `std_msgs/msg/String` (None if it is not one).
pub fn cdr_string_text(data: &[u8]) -> Option<&str> {
    let len = u32::from_le_bytes(data.get(4..8)?.try_into().ok()?) as usize;
    let bytes = data.get(8..8 + len.checked_sub(1)?)?;
    std::str::from_utf8(bytes).ok()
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
            "task_names": strings(""),
            "format": {"type": "integer", "description": "the recording's channel layout (schema::RECORDING_FORMAT); absent in format 1"}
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

#[cfg(test)]
mod tests {
    #[test]
    fn cdr_strings_round_trip() {
        let data = super::cdr_string("<robot/>");
        assert_eq!(&data[..8], &[0, 1, 0, 0, 9, 0, 0, 0]);
        assert_eq!(*data.last().unwrap(), 0);
        assert_eq!(super::cdr_string_text(&data), Some("<robot/>"));
        assert_eq!(super::cdr_string_text(&data[..6]), None);
    }
}
