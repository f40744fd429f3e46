//! `RobotBridge`: a ROS 2 robot as a [`SimBackend`]. `step` publishes the command (base twist, arm joint
//! velocities, gripper) and waits for the next valid state on /joint_states (with the base pose from /odom
//! or /tf, the world's joints and the grasp flag); the runtime's loop (`run_to_end`) drives it like any
//! simulator, so the robot's own rate paces the node: one command per state. The watchdog stops the robot
//! (zero velocities) when no valid state arrives in time or a state is not finite, and ends the run with
//! the reason. The bridge measures the state-to-command latency: from taking a fresh state off the wire
//! to the command published, which includes the QP.
use crate::command::CommandMessages;
use crate::config::{CmdVelType, Ros2Config};
use crate::msgs::{Bool, Float64MultiArray, JointState, Odometry, TfMessage, Twist, TwistStamped};
use crate::node::Ros2Node;
use crate::state::{StateReader, Verdict};
use crate::watchdog::Watchdog;
use crate::Ros2Error;
use nalgebra::DVector;
use ros2_client::builtin_interfaces::Time;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::{Publisher, Subscription};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use wbmpc_core::model::RobotModel;
use wbmpc_core::{Command, GripperCommand, Measurement};
use wbmpc_sim::{SimBackend, SimError};

/// How often and how far apart the zero command of a stop is written (`RobotBridge::publish_zero`).
const STOP_SENDS: usize = 4;
const STOP_GAP: std::time::Duration = std::time::Duration::from_millis(15);

/// Kept of the refused messages: the first ones of each run (then only counted).
const REFUSALS_KEPT: usize = 20;

/// What the bridge saw and did, for the run's metrics.json ("ros2").
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct BridgeStats {
    pub domain_id: u16,
    /// fresh states answered with a command
    pub states: usize,
    /// messages refused (wrong joint names, stale stamps, no base pose yet, ...)
    pub refused: usize,
    /// the first refusals, each with the time since the node started, s
    pub refusals: Vec<String>,
    /// taking a fresh state to publishing its command, ms: median, p99, max (`latency_ms` samples)
    pub state_to_command_ms: Option<wbmpc_runtime::metrics::Summary>,
    /// why the watchdog stopped the robot, if it did
    pub watchdog_stop: Option<String>,
    /// from the start to the first valid state (DDS discovery), s
    pub first_state_after_s: Option<f64>,
    /// the last valid state taken (x, y, theta, q...)
    pub last_state: Vec<f64>,
    #[serde(skip)]
    pub latency_ms: Vec<f64>,
}

enum CmdVel {
    Stamped(Publisher<TwistStamped>),
    Plain(Publisher<Twist>),
}

const JOINTS: Token = Token(0);
const POSE: Token = Token(1);
const WORLD: Token = Token(2);
const GRASPED: Token = Token(3);

/// A ROS 2 robot behind the runtime's `SimBackend`.
pub struct RobotBridge {
    reader: StateReader,
    joint_states: Subscription<JointState>,
    odom: Option<Subscription<Odometry>>,
    tf: Option<Subscription<TfMessage>>,
    world: Option<(String, Subscription<JointState>)>,
    grasped: Option<Subscription<Bool>>,
    cmd_vel: CmdVel,
    arm: Publisher<Float64MultiArray>,
    gripper: Option<Publisher<Float64MultiArray>>,
    out: CommandMessages,
    poll: Poll,
    events: Events,
    watchdog: Watchdog,
    startup_timeout_s: f64,
    /// when the newest fresh state was taken, and its stamp
    fresh_at: Instant,
    fresh_stamp: Time,
    started: Instant,
    last_refusal: Option<String>,
    stats: Arc<Mutex<BridgeStats>>,
    stopped: bool,
    joint_topic: String,
    /// the refusals and stops of one drain (reused: no allocation per tick)
    pending: Vec<Verdict>,
}

fn poll_error(e: std::io::Error) -> Ros2Error {
    Ros2Error::Create {
        what: "the poll of the state subscriptions".into(),
        why: e.to_string(),
    }
}

impl RobotBridge {
    /// Subscribe to the robot's state and advertise its command topics (`config` validated against `model`).
    pub fn new(
        node: &mut Ros2Node,
        model: &RobotModel,
        config: &Ros2Config,
    ) -> Result<Self, Ros2Error> {
        config.validate(model)?;
        let (s, c, q) = (&config.state, &config.command, &config.qos);
        let reader = StateReader::new(model, config);
        let poll = Poll::new().map_err(poll_error)?;
        let mut joint_states = node.subscription_qos::<JointState>(&s.joint_states, q.state)?;
        let reg = poll.registry();
        reg.register(&mut joint_states, JOINTS, Interest::READABLE)
            .map_err(poll_error)?;
        let (mut odom, mut tf) = (None, None);
        if reader.reads_odometry() {
            let mut sub = node.subscription_qos::<Odometry>(&s.odom, q.state)?;
            reg.register(&mut sub, POSE, Interest::READABLE)
                .map_err(poll_error)?;
            odom = Some(sub);
        } else {
            // /tf is reliable and deep in ROS 2 (tf2's broadcasters): every transform, not the newest only
            let mut sub = node.subscription::<TfMessage>(
                &s.tf,
                crate::config::Qos {
                    reliability: crate::config::Reliability::Reliable,
                    depth: 100,
                }
                .profile(),
            )?;
            reg.register(&mut sub, POSE, Interest::READABLE)
                .map_err(poll_error)?;
            tf = Some(sub);
        }
        let world = if s.world_joints.is_empty() {
            None
        } else {
            let mut sub = node.subscription_qos::<JointState>(&s.world_joints, q.state)?;
            reg.register(&mut sub, WORLD, Interest::READABLE)
                .map_err(poll_error)?;
            Some((s.world_joints.clone(), sub))
        };
        let grasped = if s.grasped.is_empty() {
            None
        } else {
            let mut sub = node.subscription_qos::<Bool>(&s.grasped, q.state)?;
            reg.register(&mut sub, GRASPED, Interest::READABLE)
                .map_err(poll_error)?;
            Some(sub)
        };
        let cmd_vel = match c.cmd_vel_type {
            CmdVelType::TwistStamped => CmdVel::Stamped(node.publisher_qos(&c.cmd_vel, q.command)?),
            CmdVelType::Twist => CmdVel::Plain(node.publisher_qos(&c.cmd_vel, q.command)?),
        };
        let arm = node.publisher_qos(&c.arm_velocity, q.command)?;
        let gripper = if c.gripper.is_empty() || model.gripper().is_none() {
            None
        } else {
            Some(node.publisher_qos(&c.gripper, q.command)?)
        };
        let stats = BridgeStats {
            domain_id: node.domain_id(),
            latency_ms: Vec::with_capacity(1 << 16),
            ..BridgeStats::default()
        };
        Ok(RobotBridge {
            reader,
            joint_states,
            odom,
            tf,
            world,
            grasped,
            cmd_vel,
            arm,
            gripper,
            out: CommandMessages::new(model, config),
            poll,
            events: Events::with_capacity(16),
            watchdog: Watchdog::new(config.watchdog.state_timeout_s, &s.joint_states),
            startup_timeout_s: config.watchdog.startup_timeout_s,
            fresh_at: Instant::now(),
            fresh_stamp: Time::ZERO,
            started: Instant::now(),
            last_refusal: None,
            stats: Arc::new(Mutex::new(stats)),
            stopped: false,
            joint_topic: s.joint_states.clone(),
            pending: Vec::with_capacity(8),
        })
    }

    /// The bridge's counters, shared: readable after the bridge was handed to the loop.
    pub fn stats(&self) -> Arc<Mutex<BridgeStats>> {
        self.stats.clone()
    }

    fn with_stats(&self, f: impl FnOnce(&mut BridgeStats)) {
        if let Ok(mut s) = self.stats.lock() {
            f(&mut s);
        }
    }

    fn refused(&mut self, why: String) {
        let t = self.started.elapsed().as_secs_f64();
        tracing::warn!("ros2: refused: {why}");
        self.with_stats(|s| {
            s.refused += 1;
            if s.refusals.len() < REFUSALS_KEPT {
                s.refusals.push(format!("t = {t:.3} s: {why}"));
            }
        });
        self.last_refusal = Some(why);
    }

    /// Take every waiting message; the first `Stop` verdict, or whether a fresh state came.
    fn drain(&mut self) -> Result<bool, String> {
        let mut pending = std::mem::take(&mut self.pending);
        let mut fresh = false;
        let mut judge = |v: Verdict| match v {
            Verdict::Fresh => fresh = true,
            Verdict::Taken => {}
            other => pending.push(other),
        };
        // the base pose, the world and the grasp flag before the joint states they go with
        if let Some(sub) = &self.odom {
            while let Ok(Some((m, _))) = sub.take() {
                judge(self.reader.odometry(&m));
            }
        }
        if let Some(sub) = &self.tf {
            while let Ok(Some((m, _))) = sub.take() {
                judge(self.reader.tf(&m));
            }
        }
        if let Some((topic, sub)) = &self.world {
            while let Ok(Some((m, _))) = sub.take() {
                judge(self.reader.world_joints(topic, &m));
            }
        }
        if let Some(sub) = &self.grasped {
            while let Ok(Some((m, _))) = sub.take() {
                judge(self.reader.grasped(&m));
            }
        }
        loop {
            match self.joint_states.take() {
                Ok(Some((m, _))) => {
                    let v = self.reader.joint_state(&m);
                    if v == Verdict::Fresh {
                        self.fresh_at = Instant::now();
                        self.fresh_stamp = m.header.stamp;
                    }
                    judge(v);
                }
                Ok(None) => break,
                Err(e) => {
                    judge(Verdict::Refused(format!(
                        "{}: a message that does not decode as sensor_msgs/msg/JointState: {e:?}",
                        self.joint_topic
                    )));
                    break;
                }
            }
        }
        let mut stop = None;
        for v in pending.drain(..) {
            match v {
                Verdict::Stop(why) if stop.is_none() => stop = Some(why),
                Verdict::Refused(why) => self.refused(why),
                _ => {}
            }
        }
        self.pending = pending;
        match stop {
            Some(why) => Err(why),
            None => Ok(fresh),
        }
    }

    /// Wait until `deadline` for a fresh state: Ok(true) fresh, Ok(false) none in time, Err(why) stop.
    fn wait_for_state(&mut self, deadline: Instant) -> Result<bool, String> {
        self.last_refusal = None;
        loop {
            if self.drain()? {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            if let Err(e) = self.poll.poll(&mut self.events, Some(deadline - now)) {
                if e.kind() != std::io::ErrorKind::Interrupted {
                    return Err(format!("the poll of the state topics failed: {e}"));
                }
            }
        }
    }

    fn publish_command(&mut self) -> Result<(), String> {
        match &self.cmd_vel {
            CmdVel::Stamped(p) => p
                .publish(TwistStamped {
                    header: self.out.header.clone(),
                    twist: self.out.twist,
                })
                .map_err(|e| format!("{e:?}")),
            CmdVel::Plain(p) => p.publish(self.out.twist).map_err(|e| format!("{e:?}")),
        }
        .map_err(|e| format!("cannot publish cmd_vel: {e}"))?;
        self.arm
            .publish(self.out.arm.clone())
            .map_err(|e| format!("cannot publish the arm command: {e:?}"))
    }

    /// Zero velocities to the base and the arm, sent `STOP_SENDS` times `STOP_GAP` apart: with the
    /// command QoS (reliable, depth 1, a full history refuses the write) one write can fail while the
    /// previous command is not yet acknowledged, and a node that exits right after its only write
    /// cannot repeat a lost one (both seen on the loaded 2-core machine: the robot kept its last
    /// command). Ok when at least one write went out.
    fn publish_zero(&mut self) -> Result<(), String> {
        self.out.zero();
        let mut result = Err("no write".to_string());
        for i in 0..STOP_SENDS {
            if i > 0 {
                std::thread::sleep(STOP_GAP);
            }
            match self.publish_command() {
                Ok(()) => result = Ok(()),
                Err(e) if result.is_err() => result = Err(e),
                Err(_) => {}
            }
        }
        result
    }

    /// Zero velocities to the base and the arm (`publish_zero`), and the reason into the stats and
    /// the log.
    fn stop(&mut self, why: String) -> SimError {
        let sent = self.publish_zero();
        self.stopped = true;
        let why = match sent {
            Ok(()) => format!("{why}: the robot was sent zero velocities"),
            Err(e) => format!("{why}: and the zero velocities could not be sent: {e}"),
        };
        tracing::error!("ros2 watchdog: {why}");
        self.with_stats(|s| s.watchdog_stop = Some(why.clone()));
        SimError::Watchdog(why)
    }
}

impl SimBackend for RobotBridge {
    fn name(&self) -> &'static str {
        "ros2"
    }

    /// A robot on topics cannot be put anywhere: wait for its first valid state (DDS discovery first)
    /// and start from it; a start far from `x0` (the world's `robot_start`) is a warning.
    fn reset(&mut self, x0: &DVector<f64>) -> Result<Measurement, SimError> {
        let waited = Instant::now();
        let deadline = waited + std::time::Duration::from_secs_f64(self.startup_timeout_s);
        match self.wait_for_state(deadline) {
            Ok(true) => {}
            Ok(false) => {
                return Err(SimError::Start(format!(
                    "{} (ROS_DOMAIN_ID {}): is the robot running, on this domain?",
                    Watchdog::new(self.startup_timeout_s, &self.joint_topic)
                        .expired(self.last_refusal.as_deref()),
                    self.stats.lock().map(|s| s.domain_id).unwrap_or(0)
                )))
            }
            Err(why) => return Err(self.stop(why)),
        }
        let after = waited.elapsed().as_secs_f64();
        self.with_stats(|s| s.first_state_after_s = Some(after));
        let m = self.reader.measurement().clone();
        let off = ((m.x[0] - x0[0]).powi(2) + (m.x[1] - x0[1]).powi(2)).sqrt();
        if off > 0.05 {
            tracing::warn!(
                "ros2: the robot starts {off:.3} m from the world's robot_start ({:.3}, {:.3}): the behaviour runs from where it is",
                x0[0],
                x0[1]
            );
        }
        Ok(m)
    }

    fn step(&mut self, cmd: &Command, _dt: f64) -> Result<Measurement, SimError> {
        if self.stopped {
            return Err(SimError::Watchdog(
                "the robot was stopped by the watchdog".into(),
            ));
        }
        self.out.update(cmd, self.fresh_stamp);
        if let Err(e) = self.publish_command() {
            return Err(self.stop(e));
        }
        if cmd.gripper != GripperCommand::Hold {
            if let (Some(p), Some(m)) = (&self.gripper, self.out.gripper(cmd.gripper)) {
                if let Err(e) = p.publish(m) {
                    tracing::warn!("ros2: cannot publish the gripper command: {e:?}");
                }
            }
        }
        let latency_ms = self.fresh_at.elapsed().as_secs_f64() * 1e3;
        self.with_stats(|s| {
            s.states += 1;
            s.latency_ms.push(latency_ms);
        });
        let deadline = self.watchdog.deadline(Instant::now());
        match self.wait_for_state(deadline) {
            Ok(true) => {
                let m = self.reader.measurement().clone();
                self.with_stats(|s| {
                    s.last_state.clear();
                    s.last_state.extend_from_slice(m.x.as_slice());
                });
                Ok(m)
            }
            Ok(false) => {
                let why = self.watchdog.expired(self.last_refusal.as_deref());
                Err(self.stop(why))
            }
            Err(why) => Err(self.stop(why)),
        }
    }
}

impl Drop for RobotBridge {
    /// A node that goes away leaves the robot with zero velocities (a forward velocity controller
    /// would otherwise keep the last command).
    fn drop(&mut self) {
        if !self.stopped {
            let _ = self.publish_zero();
        }
    }
}

impl BridgeStats {
    /// The latency summary from the samples (call once at the end).
    pub fn summarise(&mut self) {
        if !self.latency_ms.is_empty() {
            self.state_to_command_ms = Some(wbmpc_runtime::metrics::summarize(&self.latency_ms));
        }
    }
}
