//! `ros2.toml`: how wbmpc reaches a robot over ROS 2: topic names, QoS, the joint mapping between the robot
//! file and the robot's controllers, the watchdog and the telemetry. Every field has a default (the topics a
//! ros2_control robot with diff_drive_controller and forward_command_controller offers), so an empty file
//! or none at all is a valid configuration. Checked against the robot before anything connects.
use crate::ConfigError;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::QosProfile;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use wbmpc_core::model::RobotModel;

/// The whole `ros2.toml`.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2Config {
    pub node: NodeSection,
    pub state: StateTopics,
    pub command: CommandTopics,
    pub joints: JointMapping,
    pub qos: QosSection,
    pub watchdog: WatchdogSettings,
    pub telemetry: TelemetryTopics,
}

/// The node's own name.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct NodeSection {
    /// default "wbmpc"
    pub name: String,
    /// default "/"
    pub namespace: String,
}

impl Default for NodeSection {
    fn default() -> Self {
        NodeSection {
            name: "wbmpc".into(),
            namespace: "/".into(),
        }
    }
}

/// Where the base pose comes from.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum BasePoseSource {
    /// nav_msgs/msg/Odometry on `state.odom` (diff_drive_controller's odometry)
    Odom,
    /// the transform `state.odom_frame` -> `state.base_frame` on `state.tf`
    Tf,
}

/// The topics the node reads the robot's state from. An empty topic name turns an optional input off.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct StateTopics {
    /// sensor_msgs/msg/JointState with every arm joint (joint_state_broadcaster); default "/joint_states".
    /// Its arrival paces the node: one command per state.
    pub joint_states: String,
    /// default "odom"
    pub base_pose: BasePoseSource,
    /// default "/diff_drive_controller/odom"
    pub odom: String,
    /// default "/tf"
    pub tf: String,
    /// the fixed frame of the base pose; default "odom"
    pub odom_frame: String,
    /// the robot's base frame; default "base_link"
    pub base_frame: String,
    /// sensor_msgs/msg/JointState of world objects (e.g. "door/hinge"), optional; default "/world/joint_states"
    pub world_joints: String,
    /// std_msgs/msg/Bool, true while the gripper holds something, optional; default "/gripper/grasped"
    pub grasped: String,
}

impl Default for StateTopics {
    fn default() -> Self {
        StateTopics {
            joint_states: "/joint_states".into(),
            base_pose: BasePoseSource::Odom,
            odom: "/diff_drive_controller/odom".into(),
            tf: "/tf".into(),
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            world_joints: "/world/joint_states".into(),
            grasped: "/gripper/grasped".into(),
        }
    }
}

/// How the base command is sent.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CmdVelType {
    /// geometry_msgs/msg/TwistStamped (diff_drive_controller since Jazzy)
    TwistStamped,
    /// geometry_msgs/msg/Twist (older controllers, most mobile bases' drivers)
    Twist,
}

/// The topics the node commands the robot on.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct CommandTopics {
    /// the base's twist (base frame); default "/diff_drive_controller/cmd_vel"
    pub cmd_vel: String,
    /// default "twist_stamped"
    pub cmd_vel_type: CmdVelType,
    /// std_msgs/msg/Float64MultiArray of arm joint velocities, rad/s, in `joints.arm_order`
    /// (forward_command_controller); default "/arm_velocity_controller/commands"
    pub arm_velocity: String,
    /// std_msgs/msg/Float64MultiArray of gripper finger positions (one per gripper joint), sent when the
    /// behaviour opens or closes the gripper; optional; default "/gripper_controller/commands"
    pub gripper: String,
}

impl Default for CommandTopics {
    fn default() -> Self {
        CommandTopics {
            cmd_vel: "/diff_drive_controller/cmd_vel".into(),
            cmd_vel_type: CmdVelType::TwistStamped,
            arm_velocity: "/arm_velocity_controller/commands".into(),
            gripper: "/gripper_controller/commands".into(),
        }
    }
}

/// Between the robot file's joint names and the robot's.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct JointMapping {
    /// robot-file joint name -> the name the robot uses on its topics (unlisted joints keep their name)
    pub names: BTreeMap<String, String>,
    /// the arm controller's joint order (robot-file names), the order of the arm velocity command;
    /// default: the robot file's `arm_joints`
    pub arm_order: Vec<String>,
}

/// Reliability and depth of one group of topics.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct Qos {
    /// "reliable" or "best_effort"
    pub reliability: Reliability,
    /// keep-last depth, 1..=1000
    pub depth: usize,
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Reliability {
    Reliable,
    BestEffort,
}

impl Qos {
    pub fn profile(&self) -> QosProfile {
        let p = QosProfile::subscription_default()
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: self.depth });
        match self.reliability {
            // a command never waits for a slow reader: the next tick's replaces it
            Reliability::Reliable => p.reliability_reliable(WhenFull::Fail),
            Reliability::BestEffort => p.reliability_best_effort(),
        }
    }
}

/// QoS of the state subscriptions and of the command publishers (telemetry: reliable, depth 1;
/// /robot_description: reliable, transient local).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(default, deny_unknown_fields)]
pub struct QosSection {
    /// default best_effort, depth 1 (the newest state only; matches reliable and best-effort publishers)
    pub state: Qos,
    /// default reliable, depth 1 (what ros2_control's controllers subscribe with)
    pub command: Qos,
}

impl Default for QosSection {
    fn default() -> Self {
        QosSection {
            state: Qos {
                reliability: Reliability::BestEffort,
                depth: 1,
            },
            command: Qos {
                reliability: Reliability::Reliable,
                depth: 1,
            },
        }
    }
}

/// When the node stops the robot.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct WatchdogSettings {
    /// no valid state for this long after a command: zero velocity commands, the run ends; default 0.2 s
    pub state_timeout_s: f64,
    /// the first state must arrive within this long after start (DDS discovery takes ~0.5 s); default 20 s
    pub startup_timeout_s: f64,
}

impl Default for WatchdogSettings {
    fn default() -> Self {
        WatchdogSettings {
            state_timeout_s: 0.2,
            startup_timeout_s: 20.0,
        }
    }
}

/// What the node publishes about itself. An empty topic name turns one off.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TelemetryTopics {
    /// std_msgs/msg/String, the robot's URDF, transient local; default "/robot_description"
    pub robot_description: String,
    /// nav_msgs/msg/Path of the MPC's predicted base path (odom frame); default "/wbmpc/predicted_path"
    pub predicted_path: String,
    /// std_msgs/msg/String, the behaviour's stage; default "/wbmpc/stage"
    pub stage: String,
    /// diagnostic_msgs/msg/DiagnosticArray, the controller's status; default "/diagnostics"
    pub diagnostics: String,
    /// publish the path, stage and diagnostics every this many ticks (1 = every tick); default 10
    pub every_ticks: u32,
}

impl Default for TelemetryTopics {
    fn default() -> Self {
        TelemetryTopics {
            robot_description: "/robot_description".into(),
            predicted_path: "/wbmpc/predicted_path".into(),
            stage: "/wbmpc/stage".into(),
            diagnostics: "/diagnostics".into(),
            every_ticks: 10,
        }
    }
}

impl Ros2Config {
    /// Read `path` (TOML); unknown keys are errors, missing ones take their defaults.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            what: format!("cannot read {}: {e}", path.display()),
        })?;
        toml::from_str(&text).map_err(|e| ConfigError {
            what: format!("{}: {e}", path.display()),
        })
    }

    /// Every field in range and every joint one the robot has; the message names the key.
    pub fn validate(&self, model: &RobotModel) -> Result<(), ConfigError> {
        let err = |what: String| Err(ConfigError { what });
        let topics = [
            ("state.joint_states", &self.state.joint_states, true),
            (
                "state.odom",
                &self.state.odom,
                self.state.base_pose == BasePoseSource::Odom,
            ),
            (
                "state.tf",
                &self.state.tf,
                self.state.base_pose == BasePoseSource::Tf,
            ),
            ("state.world_joints", &self.state.world_joints, false),
            ("state.grasped", &self.state.grasped, false),
            ("command.cmd_vel", &self.command.cmd_vel, true),
            ("command.arm_velocity", &self.command.arm_velocity, true),
            ("command.gripper", &self.command.gripper, false),
            (
                "telemetry.robot_description",
                &self.telemetry.robot_description,
                false,
            ),
            (
                "telemetry.predicted_path",
                &self.telemetry.predicted_path,
                false,
            ),
            ("telemetry.stage", &self.telemetry.stage, false),
            ("telemetry.diagnostics", &self.telemetry.diagnostics, false),
        ];
        for (key, name, required) in topics {
            if name.is_empty() {
                if required {
                    return err(format!("{key} must name a topic"));
                }
                continue;
            }
            if let Err(e) = ros2_client::Name::parse(name) {
                return err(format!("{key} = {name:?} is not a ROS 2 topic name: {e:?}"));
            }
        }
        if let Err(e) = ros2_client::NodeName::new(&self.node.namespace, &self.node.name) {
            return err(format!(
                "node.name {:?} / node.namespace {:?} is not a ROS 2 node name: {e:?}",
                self.node.name, self.node.namespace
            ));
        }
        for (key, q) in [
            ("qos.state", self.qos.state),
            ("qos.command", self.qos.command),
        ] {
            if !(1..=1000).contains(&q.depth) {
                return err(format!("{key}.depth {} must be within 1..=1000", q.depth));
            }
        }
        let w = &self.watchdog;
        for (key, v) in [
            ("watchdog.state_timeout_s", w.state_timeout_s),
            ("watchdog.startup_timeout_s", w.startup_timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return err(format!(
                    "{key} = {v} must be a finite number of seconds > 0"
                ));
            }
        }
        if self.telemetry.every_ticks == 0 {
            return err("telemetry.every_ticks must be >= 1".into());
        }
        let arm: Vec<&str> = model.arm_joints().iter().map(|j| j.name.as_str()).collect();
        let mut known: Vec<&str> = arm.clone();
        if let Some(g) = model.gripper() {
            known.extend(g.joints.iter().map(String::as_str));
        }
        for robot_name in self.joints.names.keys() {
            if !known.contains(&robot_name.as_str()) {
                return err(format!(
                    "joints.names: '{robot_name}' is not a joint of robot '{}' (its joints: {})",
                    model.name(),
                    known.join(", ")
                ));
            }
        }
        if !self.joints.arm_order.is_empty() {
            let mut sorted: Vec<&str> = self.joints.arm_order.iter().map(String::as_str).collect();
            sorted.sort_unstable();
            let mut want = arm.clone();
            want.sort_unstable();
            if sorted != want {
                return err(format!(
                    "joints.arm_order [{}] must list each arm joint of robot '{}' once: {}",
                    self.joints.arm_order.join(", "),
                    model.name(),
                    arm.join(", ")
                ));
            }
        }
        Ok(())
    }

    /// The name the robot uses for the robot-file joint `robot_name`.
    pub fn ros_joint_name<'a>(&'a self, robot_name: &'a str) -> &'a str {
        self.joints
            .names
            .get(robot_name)
            .map_or(robot_name, String::as_str)
    }

    /// For each position of the arm command, the index of that joint in the model's arm joints.
    pub fn arm_command_order(&self, model: &RobotModel) -> Vec<usize> {
        let arm = model.arm_joints();
        if self.joints.arm_order.is_empty() {
            return (0..arm.len()).collect();
        }
        self.joints
            .arm_order
            .iter()
            .filter_map(|n| arm.iter().position(|j| &j.name == n))
            .collect()
    }
}

/// The DDS domain: `ROS_DOMAIN_ID` as ROS 2 reads it (unset or empty: 0; 0..=232).
pub fn domain_id_from_env() -> Result<u16, ConfigError> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(v) if v.trim().is_empty() => Ok(0),
        Ok(v) => match v.trim().parse::<u16>() {
            Ok(id) if id <= 232 => Ok(id),
            _ => Err(ConfigError {
                what: format!("ROS_DOMAIN_ID={v:?} must be a whole number within 0..=232"),
            }),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panda() -> RobotModel {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        RobotModel::resolve("panda-diffdrive", &robots).unwrap()
    }

    #[test]
    fn an_empty_file_is_the_default_configuration_and_valid() {
        let c: Ros2Config = toml::from_str("").unwrap();
        assert_eq!(c, Ros2Config::default());
        c.validate(&panda()).unwrap();
    }

    #[test]
    fn bad_keys_and_values_are_named() {
        let e = toml::from_str::<Ros2Config>("[state]\njoint_state = \"/js\"").unwrap_err();
        assert!(e.to_string().contains("joint_state"), "{e}");
        let model = panda();
        let check = |text: &str| {
            toml::from_str::<Ros2Config>(text)
                .unwrap()
                .validate(&model)
                .unwrap_err()
                .to_string()
        };
        let e = check("[watchdog]\nstate_timeout_s = -1.0");
        assert!(e.contains("watchdog.state_timeout_s = -1"), "{e}");
        let e = check("[joints]\narm_order = [\"panda_joint1\"]");
        assert!(
            e.contains("joints.arm_order") && e.contains("panda_joint7"),
            "{e}"
        );
        let e = check("[joints.names]\npanda_jiont1 = \"fr3_joint1\"");
        assert!(e.contains("'panda_jiont1'"), "{e}");
        let e = check("[command]\ncmd_vel = \"not a topic\"");
        assert!(e.contains("command.cmd_vel"), "{e}");
    }

    #[test]
    fn the_arm_order_maps_command_slots_to_model_joints() {
        let model = panda();
        let mut c = Ros2Config::default();
        assert_eq!(c.arm_command_order(&model), (0..7).collect::<Vec<_>>());
        c.joints.arm_order = (1..=7).rev().map(|i| format!("panda_joint{i}")).collect();
        c.validate(&model).unwrap();
        assert_eq!(c.arm_command_order(&model), vec![6, 5, 4, 3, 2, 1, 0]);
    }
}
