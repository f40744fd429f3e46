//! wbmpc-ros2: wbmpc over ROS 2 without a ROS install (ros2-client over RustDDS, pure Rust).
//! [`RobotBridge`] is a robot the runtime drives through topics: it implements
//! [`SimBackend`](wbmpc_sim::SimBackend), so `wbmpc_runtime::run_to_end` runs a behaviour on a ROS 2 robot
//! exactly as on a simulator (one command per state on /joint_states, a watchdog that stops the robot).
//! [`Telemetry`] publishes what the node knows (/robot_description, the predicted path, the stage,
//! /diagnostics). [`serve`] puts one of wbmpc's simulators behind the same topics (`wbmpc ros2-robot`).
//! Topics, QoS and the joint mapping: [`Ros2Config`] (`ros2.toml`); the domain: `ROS_DOMAIN_ID`.
pub mod bridge;
pub mod command;
pub mod config;
pub mod msgs;
pub mod node;
pub mod robot;
pub mod state;
pub mod telemetry;
pub mod watchdog;

pub use bridge::{BridgeStats, RobotBridge};
pub use config::{domain_id_from_env, Ros2Config};
pub use node::Ros2Node;
pub use robot::{serve, ServeOptions, ServeStats};
pub use telemetry::Telemetry;
pub use watchdog::Watchdog;

/// A `ros2.toml` that cannot be used, or a bad `ROS_DOMAIN_ID`; the message names the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{what}")]
pub struct ConfigError {
    pub what: String,
}

/// What can go wrong on the ROS 2 side.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Ros2Error {
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// the DDS participant, node, topic, publisher or subscription could not be made
    #[error("ROS 2: cannot create {what}: {why}")]
    Create { what: String, why: String },
    /// a simulator behind `serve` failed
    #[error(transparent)]
    Sim(#[from] wbmpc_sim::SimError),
}
