//! `Telemetry`: what the node publishes about itself for RViz, Foxglove and `ros2 topic echo`: the robot's
//! URDF on /robot_description (transient local: late joiners get it), and from the tick records the MPC's
//! predicted base path (nav_msgs/Path in the odom frame), the stage (std_msgs/String) and the controller's
//! status on /diagnostics, every `telemetry.every_ticks` ticks.
use crate::config::{Qos, Reliability, Ros2Config};
use crate::msgs::{
    DiagnosticArray, DiagnosticStatus, Header, KeyValue, Path, Pose, PoseStamped, StringMsg,
};
use crate::node::Ros2Node;
use crate::Ros2Error;
use ros2_client::builtin_interfaces::Time;
use ros2_client::qos::{Durability, History};
use ros2_client::{Publisher, QosProfile};
use wbmpc_core::model::RobotModel;
use wbmpc_core::solver::ControlMode;
use wbmpc_runtime::{Level, TickRecord};

/// The node's own topics.
pub struct Telemetry {
    path: Option<Publisher<Path>>,
    stage: Option<Publisher<StringMsg>>,
    diagnostics: Option<Publisher<DiagnosticArray>>,
    /// kept alive: a transient-local writer serves late subscribers while it exists
    _description: Option<Publisher<StringMsg>>,
    nx: usize,
    frame: String,
    every: u32,
    ticks: u32,
    last_stage: String,
}

impl Telemetry {
    /// Advertise the configured topics and publish the URDF of `model` once.
    pub fn new(
        node: &mut Ros2Node,
        model: &RobotModel,
        config: &Ros2Config,
    ) -> Result<Self, Ros2Error> {
        let t = &config.telemetry;
        let qos = Qos {
            reliability: Reliability::Reliable,
            depth: 1,
        };
        let mut description = None;
        if !t.robot_description.is_empty() {
            let latched = QosProfile::publisher_default()
                .durability(Durability::TransientLocal)
                .history(History::KeepLast { depth: 1 });
            let p: Publisher<StringMsg> = node.publisher(&t.robot_description, latched)?;
            let urdf =
                std::fs::read_to_string(model.urdf_path()).map_err(|e| Ros2Error::Create {
                    what: "/robot_description".into(),
                    why: format!("cannot read {}: {e}", model.urdf_path().display()),
                })?;
            p.publish(StringMsg { data: urdf })
                .map_err(|e| Ros2Error::Create {
                    what: "/robot_description".into(),
                    why: format!("{e:?}"),
                })?;
            description = Some(p);
        }
        let opt = |name: &str| (!name.is_empty()).then(|| name.to_string());
        Ok(Telemetry {
            path: opt(&t.predicted_path)
                .map(|n| node.publisher_qos(&n, qos))
                .transpose()?,
            stage: opt(&t.stage)
                .map(|n| node.publisher_qos(&n, qos))
                .transpose()?,
            diagnostics: opt(&t.diagnostics)
                .map(|n| node.publisher_qos(&n, qos))
                .transpose()?,
            _description: description,
            nx: model.nx(),
            frame: config.state.odom_frame.clone(),
            every: t.every_ticks,
            ticks: 0,
            last_stage: String::new(),
        })
    }

    /// Publish from one tick's record: every `every_ticks` ticks, and at once on a stage change or a
    /// diagnostic. Failures to publish are logged, never raised (telemetry must not stop the robot).
    pub fn on_tick(&mut self, r: &TickRecord) {
        self.ticks += 1;
        let stage_changed = r.stage != self.last_stage;
        if !(self.ticks.is_multiple_of(self.every) || stage_changed || !r.diagnostics.is_empty()) {
            return;
        }
        let stamp = Time::now();
        let header = Header::new(stamp, &self.frame);
        if let Some(p) = &self.stage {
            if stage_changed || self.ticks.is_multiple_of(self.every) {
                let _ = p.publish(StringMsg {
                    data: r.stage.clone(),
                });
            }
        }
        self.last_stage.clone_from(&r.stage);
        if let Some(p) = &self.path {
            let poses = r
                .predicted_x
                .chunks_exact(self.nx)
                .map(|x| PoseStamped {
                    header: header.clone(),
                    pose: Pose::planar(x[0], x[1], 0.0, x[2]),
                })
                .collect();
            if let Err(e) = p.publish(Path {
                header: header.clone(),
                poses,
            }) {
                tracing::debug!("ros2: predicted path not published: {e:?}");
            }
        }
        if let Some(p) = &self.diagnostics {
            let worst = r.diagnostics.iter().map(|d| d.level).max();
            let level = match (r.mode, worst) {
                (ControlMode::Stopping | ControlMode::Stopped, _) | (_, Some(Level::Error)) => 2,
                (ControlMode::Holding, _) | (_, Some(Level::Warning)) => 1,
                _ => 0,
            };
            let message = r.diagnostics.last().map_or_else(
                || format!("{:?}", r.mode).to_lowercase(),
                |d| d.message.clone(),
            );
            let kv = |k: &str, v: String| KeyValue {
                key: k.into(),
                value: v,
            };
            let status = DiagnosticStatus {
                level,
                name: "wbmpc: controller".into(),
                message,
                hardware_id: String::new(),
                values: vec![
                    kv("t_s", format!("{:.3}", r.t)),
                    kv("stage", r.stage.clone()),
                    kv("mode", format!("{:?}", r.mode)),
                    kv(
                        "qp_status",
                        r.qp_status
                            .map_or("none".into(), |s| s.as_str().to_string()),
                    ),
                    kv("feedback_ms", format!("{:.3}", r.feedback_ms)),
                ],
            };
            if let Err(e) = p.publish(DiagnosticArray {
                header,
                status: vec![status],
            }) {
                tracing::debug!("ros2: diagnostics not published: {e:?}");
            }
        }
    }
}
