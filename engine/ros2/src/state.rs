//! The measured state over ROS 2, both ways: [`StateReader`] (the node) builds a [`Measurement`] from
//! /joint_states, the base pose (/odom or /tf), the world's joints and the grasp flag, judging every
//! message ([`Verdict`]); [`StateMessages`] (a robot, e.g. `ros2-robot`) turns a measurement into them.
use crate::config::{BasePoseSource, Ros2Config};
use crate::msgs::{
    stamp_s, Bool, Header, JointState, Odometry, Pose, PoseWithCovariance, TfMessage, Transform,
    TransformStamped, TwistWithCovariance,
};
use nalgebra::DVector;
use ros2_client::builtin_interfaces::Time;
use wbmpc_core::model::RobotModel;
use wbmpc_core::Measurement;

/// What a state message did.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// a complete, fresh state: the node answers it with a command
    Fresh,
    /// taken in (a base pose, a world joint), no new state yet
    Taken,
    /// not used, with why (wrong joint names, an old stamp, no base pose yet): the watchdog stops the
    /// robot if no valid state follows in time
    Refused(String),
    /// unusable and dangerous (a non-finite value): the robot is stopped at once
    Stop(String),
}

/// The node's view of the robot, assembled from its state topics.
pub struct StateReader {
    /// ROS names of the arm joints, model order
    arm_names: Vec<String>,
    joint_topic: String,
    pose_topic: String,
    source: BasePoseSource,
    odom_frame: String,
    base_frame: String,
    /// a base pose older than this (relative to the joint states) is stale, s
    max_pose_lag_s: f64,
    /// (x, y, yaw), its stamp in s
    base: Option<([f64; 3], f64)>,
    last_joint_stamp: Option<Time>,
    t0_s: Option<f64>,
    measurement: Measurement,
}

impl StateReader {
    pub fn new(model: &RobotModel, config: &Ros2Config) -> Self {
        let s = &config.state;
        StateReader {
            arm_names: model
                .arm_joints()
                .iter()
                .map(|j| config.ros_joint_name(&j.name).to_string())
                .collect(),
            joint_topic: s.joint_states.clone(),
            pose_topic: match s.base_pose {
                BasePoseSource::Odom => s.odom.clone(),
                BasePoseSource::Tf => s.tf.clone(),
            },
            source: s.base_pose,
            odom_frame: s.odom_frame.clone(),
            base_frame: s.base_frame.clone(),
            max_pose_lag_s: config.watchdog.state_timeout_s,
            base: None,
            last_joint_stamp: None,
            t0_s: None,
            measurement: Measurement::new(0.0, DVector::zeros(model.nx())),
        }
    }

    /// The latest complete state; its `t` counts from the first fresh state's stamp.
    pub fn measurement(&self) -> &Measurement {
        &self.measurement
    }

    /// One /joint_states message: a fresh state when it carries every arm joint, finite, with a stamp
    /// newer than the last one, and a base pose is known.
    pub fn joint_state(&mut self, msg: &JointState) -> Verdict {
        let topic = &self.joint_topic;
        if msg.name.len() != msg.position.len() {
            return Verdict::Refused(format!(
                "{topic}: {} names but {} positions",
                msg.name.len(),
                msg.position.len()
            ));
        }
        let missing: Vec<&str> = self
            .arm_names
            .iter()
            .filter(|n| !msg.name.contains(n))
            .map(String::as_str)
            .collect();
        if !missing.is_empty() {
            return Verdict::Refused(format!(
                "{topic}: no position for arm joint(s) {} (the message names: {})",
                missing.join(", "),
                if msg.name.is_empty() {
                    "none".to_string()
                } else {
                    msg.name.join(", ")
                }
            ));
        }
        let position = |name: &str| {
            let k = msg.name.iter().position(|n| n == name).unwrap_or(0);
            msg.position[k]
        };
        if let Some(name) = self
            .arm_names
            .iter()
            .find(|n| !position(n.as_str()).is_finite())
        {
            return Verdict::Stop(format!(
                "{topic}: the position of '{name}' is {}",
                position(name.as_str())
            ));
        }
        if let Some(last) = self.last_joint_stamp {
            if msg.header.stamp <= last {
                return Verdict::Refused(format!(
                    "{topic}: stale state (stamp {:.3} s is not newer than the last, {:.3} s)",
                    stamp_s(&msg.header.stamp),
                    stamp_s(&last)
                ));
            }
        }
        let stamp = stamp_s(&msg.header.stamp);
        let Some((pose, pose_stamp)) = self.base else {
            return Verdict::Refused(format!("{topic}: no base pose on {} yet", self.pose_topic));
        };
        if stamp - pose_stamp > self.max_pose_lag_s {
            return Verdict::Refused(format!(
                "stale base pose: the last on {} is {:.3} s older than the joint states",
                self.pose_topic,
                stamp - pose_stamp
            ));
        }
        self.last_joint_stamp = Some(msg.header.stamp);
        let t0 = *self.t0_s.get_or_insert(stamp);
        self.measurement.t = stamp - t0;
        self.measurement.x[0] = pose[0];
        self.measurement.x[1] = pose[1];
        self.measurement.x[2] = pose[2];
        for (i, name) in self.arm_names.iter().enumerate() {
            self.measurement.x[3 + i] = position(name.as_str());
        }
        Verdict::Fresh
    }

    /// One nav_msgs/Odometry message (with `base_pose = "odom"`).
    pub fn odometry(&mut self, msg: &Odometry) -> Verdict {
        let topic = self.pose_topic.clone();
        self.base_pose(&topic, &msg.pose.pose, &msg.header.stamp)
    }

    /// One /tf message: the transform odom_frame -> base_frame, if it carries it (with `base_pose = "tf"`).
    pub fn tf(&mut self, msg: &TfMessage) -> Verdict {
        let topic = self.pose_topic.clone();
        let wanted = msg.transforms.iter().rev().find(|t| {
            t.child_frame_id.trim_start_matches('/') == self.base_frame.trim_start_matches('/')
                && t.header.frame_id.trim_start_matches('/')
                    == self.odom_frame.trim_start_matches('/')
        });
        match wanted {
            Some(t) => {
                let pose = Pose {
                    position: t.transform.translation,
                    orientation: t.transform.rotation,
                };
                self.base_pose(&topic, &pose, &t.header.stamp)
            }
            None => Verdict::Taken,
        }
    }

    /// Whether `base_pose` reads odometry (else /tf).
    pub fn reads_odometry(&self) -> bool {
        self.source == BasePoseSource::Odom
    }

    fn base_pose(&mut self, topic: &str, pose: &Pose, stamp: &Time) -> Verdict {
        let p = pose.position;
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Verdict::Stop(format!(
                "{topic}: base position ({}, {}) is not finite",
                p.x, p.y
            ));
        }
        let Some(yaw) = pose.orientation.yaw() else {
            let o = pose.orientation;
            let finite = [o.x, o.y, o.z, o.w].iter().all(|v| v.is_finite());
            let why = format!(
                "{topic}: base orientation ({}, {}, {}, {}) is not a unit quaternion",
                o.x, o.y, o.z, o.w
            );
            return if finite {
                Verdict::Refused(why)
            } else {
                Verdict::Stop(why)
            };
        };
        self.base = Some(([p.x, p.y, yaw], stamp_s(stamp)));
        Verdict::Taken
    }

    /// One world-joints message (e.g. "door/hinge"): replaces the world joints it names.
    pub fn world_joints(&mut self, topic: &str, msg: &JointState) -> Verdict {
        if msg.name.len() != msg.position.len() {
            return Verdict::Refused(format!(
                "{topic}: {} names but {} positions",
                msg.name.len(),
                msg.position.len()
            ));
        }
        for (name, &q) in msg.name.iter().zip(&msg.position) {
            if !q.is_finite() {
                return Verdict::Stop(format!("{topic}: world joint '{name}' is {q}"));
            }
            let joints = &mut self.measurement.world_joints;
            match joints.iter_mut().find(|(n, _)| n == name) {
                Some(slot) => slot.1 = q,
                None => joints.push((name.clone(), q)),
            }
        }
        Verdict::Taken
    }

    /// One grasp-flag message.
    pub fn grasped(&mut self, msg: &Bool) -> Verdict {
        self.measurement.grasped = msg.data;
        Verdict::Taken
    }
}

/// A measurement as the messages a ros2_control robot publishes (the robot side of [`StateReader`]).
pub struct StateMessages {
    pub joint_state: JointState,
    pub odometry: Odometry,
    pub tf: TfMessage,
    pub world_joints: JointState,
    pub grasped: Bool,
}

impl StateMessages {
    pub fn new(model: &RobotModel, config: &Ros2Config) -> Self {
        let s = &config.state;
        let header = Header::new(Time::ZERO, "");
        let base_pose = Pose::planar(0.0, 0.0, 0.0, 0.0);
        StateMessages {
            joint_state: JointState {
                header: header.clone(),
                name: model
                    .arm_joints()
                    .iter()
                    .map(|j| config.ros_joint_name(&j.name).to_string())
                    .collect(),
                position: vec![0.0; model.arm_joints().len()],
                velocity: Vec::new(),
                effort: Vec::new(),
            },
            odometry: Odometry {
                header: Header::new(Time::ZERO, &s.odom_frame),
                child_frame_id: s.base_frame.clone(),
                pose: PoseWithCovariance {
                    pose: base_pose,
                    covariance: Default::default(),
                },
                twist: TwistWithCovariance::default(),
            },
            tf: TfMessage {
                transforms: vec![TransformStamped {
                    header: Header::new(Time::ZERO, &s.odom_frame),
                    child_frame_id: s.base_frame.clone(),
                    transform: Transform {
                        translation: base_pose.position,
                        rotation: base_pose.orientation,
                    },
                }],
            },
            world_joints: JointState {
                header,
                name: Vec::new(),
                position: Vec::new(),
                velocity: Vec::new(),
                effort: Vec::new(),
            },
            grasped: Bool { data: false },
        }
    }

    /// Fill every message from `m`, stamped `stamp`.
    pub fn update(&mut self, m: &Measurement, stamp: Time) {
        let x = m.x.as_slice();
        self.joint_state.header.stamp = stamp;
        self.joint_state.position.copy_from_slice(&x[3..]);
        let pose = Pose::planar(x[0], x[1], 0.0, x[2]);
        self.odometry.header.stamp = stamp;
        self.odometry.pose.pose = pose;
        let t = &mut self.tf.transforms[0];
        t.header.stamp = stamp;
        t.transform = Transform {
            translation: pose.position,
            rotation: pose.orientation,
        };
        self.world_joints.header.stamp = stamp;
        self.world_joints.name.clear();
        self.world_joints.position.clear();
        for (n, q) in &m.world_joints {
            self.world_joints.name.push(n.clone());
            self.world_joints.position.push(*q);
        }
        self.grasped.data = m.grasped;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panda() -> RobotModel {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        RobotModel::resolve("panda-diffdrive", &robots).unwrap()
    }

    fn robot_state(model: &RobotModel, t_ns: i64) -> (StateMessages, Measurement) {
        let mut x = model.default_state();
        x[0] = 0.5;
        x[1] = -0.25;
        x[2] = 2.5;
        let mut m = Measurement::new(0.0, x);
        m.world_joints = vec![("door/hinge".into(), 0.3)];
        m.grasped = true;
        let mut msgs = StateMessages::new(model, &Ros2Config::default());
        msgs.update(&m, Time::from_nanos(t_ns));
        (msgs, m)
    }

    #[test]
    fn a_measurement_survives_the_messages_both_ways() {
        let model = panda();
        let config = Ros2Config::default();
        let (msgs, m) = robot_state(&model, 5_000_000_000);
        let mut reader = StateReader::new(&model, &config);
        assert!(
            matches!(reader.joint_state(&msgs.joint_state), Verdict::Refused(e) if e.contains("no base pose"))
        );
        assert_eq!(reader.odometry(&msgs.odometry), Verdict::Taken);
        reader.world_joints("/world/joint_states", &msgs.world_joints);
        reader.grasped(&msgs.grasped);
        assert_eq!(reader.joint_state(&msgs.joint_state), Verdict::Fresh);
        let got = reader.measurement();
        assert_eq!(got.t, 0.0);
        assert!((&got.x - &m.x).amax() < 1e-15, "{} vs {}", got.x, m.x);
        assert_eq!(got.world_joints, m.world_joints);
        assert!(got.grasped);
        // the same through /tf
        let mut tf_config = Ros2Config::default();
        tf_config.state.base_pose = BasePoseSource::Tf;
        let mut reader = StateReader::new(&model, &tf_config);
        assert_eq!(reader.tf(&msgs.tf), Verdict::Taken);
        assert_eq!(reader.joint_state(&msgs.joint_state), Verdict::Fresh);
        assert!((&reader.measurement().x - &m.x).amax() < 1e-15);
    }

    #[test]
    fn malformed_stale_and_non_finite_states_are_judged_with_a_reason() {
        let model = panda();
        let mut reader = StateReader::new(&model, &Ros2Config::default());
        let (msgs, _) = robot_state(&model, 1_000_000_000);
        reader.odometry(&msgs.odometry);
        assert_eq!(reader.joint_state(&msgs.joint_state), Verdict::Fresh);
        // the same stamp again
        let v = reader.joint_state(&msgs.joint_state);
        assert!(
            matches!(&v, Verdict::Refused(e) if e.contains("stale")),
            "{v:?}"
        );
        // another robot's joints
        let mut wrong = msgs.joint_state.clone();
        wrong.name[2] = "fr3_joint3".into();
        wrong.header.stamp = Time::from_nanos(2_000_000_000);
        let v = reader.joint_state(&wrong);
        assert!(
            matches!(&v, Verdict::Refused(e) if e.contains("panda_joint3") && e.contains("fr3_joint3")),
            "{v:?}"
        );
        // NaN stops
        let mut nan = msgs.joint_state.clone();
        nan.position[4] = f64::NAN;
        nan.header.stamp = Time::from_nanos(3_000_000_000);
        let v = reader.joint_state(&nan);
        assert!(
            matches!(&v, Verdict::Stop(e) if e.contains("'panda_joint5' is NaN")),
            "{v:?}"
        );
        let mut odom = msgs.odometry.clone();
        odom.pose.pose.position.x = f64::INFINITY;
        assert!(matches!(reader.odometry(&odom), Verdict::Stop(_)));
        // a base pose that stopped arriving
        let mut late = msgs.joint_state.clone();
        late.header.stamp = Time::from_nanos(4_000_000_000);
        let v = reader.joint_state(&late);
        assert!(
            matches!(&v, Verdict::Refused(e) if e.contains("stale base pose")),
            "{v:?}"
        );
    }
}
