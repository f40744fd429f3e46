//! `serve`: one of wbmpc's simulators (any [`SimBackend`]) behind the topics a ros2_control robot offers
//! (`wbmpc ros2-robot`), so the node is tested end to end without ROS. Every tick of wall-clock time it
//! publishes the state (/odom and /tf, the world's joints, the grasp flag, then /joint_states, stamped
//! with the simulation time from the moment it started), waits out the tick taking commands, and steps the
//! simulator with the newest ones: a robot that does not wait for its controller. A base command that
//! answers the state just published gives the loopback round trip (TwistStamped's stamp is the stamp of
//! the state the node computed it from). No command for `command_timeout_s`: zero velocities, like
//! diff_drive_controller's cmd_vel_timeout.
use crate::command::CommandReader;
use crate::config::{CmdVelType, Qos, Reliability, Ros2Config};
use crate::msgs::{Bool, Float64MultiArray, JointState, Odometry, TfMessage, Twist, TwistStamped};
use crate::node::Ros2Node;
use crate::state::StateMessages;
use crate::Ros2Error;
use nalgebra::DVector;
use ros2_client::builtin_interfaces::Time;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::{Publisher, Subscription};
use std::time::{Duration, Instant};
use wbmpc_core::model::RobotModel;
use wbmpc_runtime::metrics::{summarize, Summary};
use wbmpc_runtime::StopRequest;
use wbmpc_sim::SimBackend;

/// How `serve` runs the simulator.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// the robot's state and control period, s; default 0.01
    pub tick_s: f64,
    /// stop after this much simulated time, s; None: until `stop`
    pub max_duration_s: Option<f64>,
    /// no command for this long: zero velocities; default 0.5 s
    pub command_timeout_s: f64,
    /// the state the simulator starts in (at rest)
    pub start: DVector<f64>,
    /// set to end the loop (a signal handler)
    pub stop: StopRequest,
}

/// What the simulated robot saw.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ServeStats {
    pub sim: String,
    pub domain_id: u16,
    /// states published
    pub states: usize,
    /// base commands received
    pub commands: usize,
    /// ticks stepped with a command that answered the state of that tick
    pub on_time: usize,
    /// ticks stepped with an older command (the answer came late, or not at all)
    pub late: usize,
    /// commands refused (wrong length, not finite)
    pub refused: usize,
    pub refusals: Vec<String>,
    /// the state published to its base command received, ms (the whole loopback round trip)
    pub state_to_command_ms: Option<Summary>,
    /// simulated time when the loop ended, s
    pub duration_s: f64,
    pub end_reason: String,
}

const CMD_VEL: Token = Token(0);
const ARM: Token = Token(1);
const GRIPPER: Token = Token(2);

enum CmdVelSub {
    Stamped(Subscription<TwistStamped>),
    Plain(Subscription<Twist>),
}

/// The simulator's publishers and subscriptions.
struct Topics {
    odom: Option<Publisher<Odometry>>,
    tf: Option<Publisher<TfMessage>>,
    world: Option<Publisher<JointState>>,
    grasped: Option<Publisher<Bool>>,
    joint_states: Publisher<JointState>,
    cmd_vel: CmdVelSub,
    arm: Subscription<Float64MultiArray>,
    gripper: Option<Subscription<Float64MultiArray>>,
}

fn poll_error(e: std::io::Error) -> Ros2Error {
    Ros2Error::Create {
        what: "the poll of the command subscriptions".into(),
        why: e.to_string(),
    }
}

impl Topics {
    fn new(node: &mut Ros2Node, config: &Ros2Config, poll: &Poll) -> Result<Self, Ros2Error> {
        let (s, c) = (&config.state, &config.command);
        // what ros2_control's broadcasters and controllers use: reliable
        let out = Qos {
            reliability: Reliability::Reliable,
            depth: 1,
        };
        let opt = |n: &String| (!n.is_empty()).then(|| n.clone());
        let reg = poll.registry();
        let cmd_vel = match c.cmd_vel_type {
            CmdVelType::TwistStamped => {
                let mut sub = node.subscription_qos(&c.cmd_vel, config.qos.command)?;
                reg.register(&mut sub, CMD_VEL, Interest::READABLE)
                    .map_err(poll_error)?;
                CmdVelSub::Stamped(sub)
            }
            CmdVelType::Twist => {
                let mut sub = node.subscription_qos(&c.cmd_vel, config.qos.command)?;
                reg.register(&mut sub, CMD_VEL, Interest::READABLE)
                    .map_err(poll_error)?;
                CmdVelSub::Plain(sub)
            }
        };
        let mut arm = node.subscription_qos(&c.arm_velocity, config.qos.command)?;
        reg.register(&mut arm, ARM, Interest::READABLE)
            .map_err(poll_error)?;
        let gripper = match opt(&c.gripper) {
            Some(n) => {
                let mut sub = node.subscription_qos(&n, config.qos.command)?;
                reg.register(&mut sub, GRIPPER, Interest::READABLE)
                    .map_err(poll_error)?;
                Some(sub)
            }
            None => None,
        };
        Ok(Topics {
            odom: opt(&s.odom)
                .map(|n| node.publisher_qos(&n, out))
                .transpose()?,
            tf: opt(&s.tf)
                .map(|n| node.publisher_qos(&n, out))
                .transpose()?,
            world: opt(&s.world_joints)
                .map(|n| node.publisher_qos(&n, out))
                .transpose()?,
            grasped: opt(&s.grasped)
                .map(|n| node.publisher_qos(&n, out))
                .transpose()?,
            joint_states: node.publisher_qos(&s.joint_states, out)?,
            cmd_vel,
            arm,
            gripper,
        })
    }

    /// The state, base pose first: a reader that takes /joint_states finds its base pose there.
    fn publish(&self, m: &StateMessages, with_world: bool) {
        let log = |what: &str, r: Result<(), String>| {
            if let Err(e) = r {
                tracing::debug!("ros2-robot: {what} not published: {e}");
            }
        };
        if let Some(p) = &self.odom {
            log(
                "odom",
                p.publish(m.odometry.clone()).map_err(|e| format!("{e:?}")),
            );
        }
        if let Some(p) = &self.tf {
            log("tf", p.publish(m.tf.clone()).map_err(|e| format!("{e:?}")));
        }
        if let (Some(p), true) = (&self.world, with_world) {
            log(
                "world joints",
                p.publish(m.world_joints.clone())
                    .map_err(|e| format!("{e:?}")),
            );
        }
        if let Some(p) = &self.grasped {
            log(
                "grasped",
                p.publish(m.grasped).map_err(|e| format!("{e:?}")),
            );
        }
        log(
            "joint_states",
            self.joint_states
                .publish(m.joint_state.clone())
                .map_err(|e| format!("{e:?}")),
        );
    }
}

/// Run `backend` behind the robot topics of `config` until `options.stop`, the time limit or a
/// simulator error (returned as the end reason; the stats are returned either way).
pub fn serve(
    node: &mut Ros2Node,
    model: &RobotModel,
    config: &Ros2Config,
    backend: &mut dyn SimBackend,
    options: &ServeOptions,
) -> Result<ServeStats, Ros2Error> {
    config.validate(model)?;
    let mut poll = Poll::new().map_err(poll_error)?;
    let topics = Topics::new(node, config, &poll)?;
    let mut events = Events::with_capacity(16);
    let mut msgs = StateMessages::new(model, config);
    let mut reader = CommandReader::new(model, config);
    let mut stats = ServeStats {
        sim: backend.name().to_string(),
        domain_id: node.domain_id(),
        end_reason: "stopped".into(),
        ..ServeStats::default()
    };
    let mut rtt_ms: Vec<f64> = Vec::with_capacity(1 << 16);
    let tick = Duration::from_secs_f64(options.tick_s);
    let command_timeout = Duration::from_secs_f64(options.command_timeout_s);
    let mut meas = backend.reset(&options.start)?;
    // stamps: the simulation time, from the wall-clock time the simulator started
    let epoch_ns = Time::now().to_nanos();
    let mut next_deadline = Instant::now() + tick;
    let mut last_command: Option<Instant> = None;
    let refuse = |stats: &mut ServeStats, why: String| {
        tracing::warn!("ros2-robot: {why}");
        stats.refused += 1;
        if stats.refusals.len() < 20 {
            stats.refusals.push(why);
        }
    };
    loop {
        if options.stop.requested().is_some() {
            stats.end_reason = "interrupted".into();
            break;
        }
        if options.max_duration_s.is_some_and(|d| meas.t >= d - 1e-9) {
            stats.end_reason = "time_limit".into();
            break;
        }
        let stamp = Time::from_nanos(epoch_ns + (meas.t * 1e9).round() as i64);
        msgs.update(&meas, stamp);
        topics.publish(&msgs, !meas.world_joints.is_empty());
        let published = Instant::now();
        stats.states += 1;
        let mut answered = false;
        // a tick that overran (a slow simulator step) starts the schedule again from now: the next
        // command still gets its whole tick, as on a robot that drops a cycle instead of bursting
        if next_deadline <= published {
            next_deadline = published + tick;
        }
        let deadline = next_deadline;
        next_deadline += tick;
        loop {
            // take everything that came
            match &topics.cmd_vel {
                CmdVelSub::Stamped(sub) => {
                    while let Ok(Some((m, _))) = sub.take() {
                        stats.commands += 1;
                        last_command = Some(Instant::now());
                        if m.header.stamp == stamp && !answered {
                            answered = true;
                            rtt_ms.push(published.elapsed().as_secs_f64() * 1e3);
                        }
                        if let Err(e) = reader.twist(&m.twist) {
                            refuse(&mut stats, e);
                        }
                    }
                }
                CmdVelSub::Plain(sub) => {
                    while let Ok(Some((m, _))) = sub.take() {
                        stats.commands += 1;
                        last_command = Some(Instant::now());
                        if let Err(e) = reader.twist(&m) {
                            refuse(&mut stats, e);
                        }
                    }
                }
            }
            while let Ok(Some((m, _))) = topics.arm.take() {
                if let Err(e) = reader.arm(&m) {
                    refuse(&mut stats, e);
                }
            }
            if let Some(sub) = &topics.gripper {
                while let Ok(Some((m, _))) = sub.take() {
                    if let Err(e) = reader.gripper(&m) {
                        refuse(&mut stats, e);
                    }
                }
            }
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            let _ = poll.poll(&mut events, Some(deadline - now));
        }
        if answered {
            stats.on_time += 1;
        } else if last_command.is_some() {
            stats.late += 1;
        }
        if last_command.is_some_and(|t| t.elapsed() > command_timeout) {
            reader.zero();
        }
        let cmd = reader.command(&meas.x, options.tick_s);
        meas = match backend.step(&cmd, options.tick_s) {
            Ok(m) => m,
            Err(e) => {
                stats.end_reason = format!("sim_error: {e}");
                break;
            }
        };
    }
    stats.duration_s = meas.t;
    if !rtt_ms.is_empty() {
        stats.state_to_command_ms = Some(summarize(&rtt_ms));
    }
    Ok(stats)
}
