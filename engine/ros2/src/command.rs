//! The command over ROS 2, both ways: [`CommandMessages`] (the node) turns a [`Command`] into the base's
//! twist, the arm's joint velocities and the gripper's finger positions; [`CommandReader`] (a robot, e.g.
//! `ros2-robot`) turns them back into a [`Command`]. Wheel speeds and the twist convert through the robot
//! file's wheel radius and track width: v = R/2 (wl + wr), omega = R/L (wr - wl).
use crate::config::Ros2Config;
use crate::msgs::{Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout, Twist};
use nalgebra::DVector;
use ros2_client::builtin_interfaces::Time;
use wbmpc_core::model::{BaseKind, RobotModel};
use wbmpc_core::{Command, GripperCommand};

/// The base's controls as a twist (base frame): linear m/s, angular rad/s.
fn twist_of(base: &BaseKind, u: &[f64]) -> Twist {
    let mut t = Twist::default();
    match *base {
        BaseKind::DiffDrive {
            wheel_radius: r,
            track_width: l,
        } => {
            t.linear.x = 0.5 * r * (u[0] + u[1]);
            t.angular.z = r / l * (u[1] - u[0]);
        }
        BaseKind::Omni => {
            t.linear.x = u[0];
            t.linear.y = u[1];
            t.angular.z = u[2];
        }
    }
    t
}

/// The base's controls from a twist (the inverse of `twist_of`; a diff-drive base ignores linear.y).
fn controls_of(base: &BaseKind, t: &Twist, u: &mut [f64]) {
    match *base {
        BaseKind::DiffDrive {
            wheel_radius: r,
            track_width: l,
        } => {
            u[0] = (t.linear.x - 0.5 * l * t.angular.z) / r;
            u[1] = (t.linear.x + 0.5 * l * t.angular.z) / r;
        }
        BaseKind::Omni => {
            u[0] = t.linear.x;
            u[1] = t.linear.y;
            u[2] = t.angular.z;
        }
    }
}

/// One command as messages, refilled in place every tick, within the robot file's control limits.
pub struct CommandMessages {
    base: BaseKind,
    nb: usize,
    /// |u_i| <= u_max[i]: the base's (wheel_speed_max_radps, or speed and turn rate) and the arm joints'
    /// URDF velocities times the robot file's velocity_scale
    u_max: Vec<f64>,
    /// the controls as sent (clamped)
    u: Vec<f64>,
    /// arm command slot -> model arm joint
    order: Vec<usize>,
    /// finger positions when open / closed, one entry per gripper joint
    gripper_open: Vec<f64>,
    gripper_closed: Vec<f64>,
    pub header: Header,
    pub twist: Twist,
    pub arm: Float64MultiArray,
}

impl CommandMessages {
    pub fn new(model: &RobotModel, config: &Ros2Config) -> Self {
        let order = config.arm_command_order(model);
        let (open, closed) = model.gripper().map_or((Vec::new(), Vec::new()), |g| {
            (vec![g.open; g.joints.len()], vec![g.closed; g.joints.len()])
        });
        let mut u_max = model.base_control_max().to_vec();
        u_max.extend(
            model
                .arm_joints()
                .iter()
                .map(|j| j.velocity * model.velocity_scale()),
        );
        CommandMessages {
            base: model.base().clone(),
            nb: model.base().n_controls(),
            u: vec![0.0; u_max.len()],
            u_max,
            arm: Float64MultiArray {
                layout: MultiArrayLayout {
                    dim: vec![MultiArrayDimension {
                        label: "joints".into(),
                        size: order.len() as u32,
                        stride: order.len() as u32,
                    }],
                    data_offset: 0,
                },
                data: vec![0.0; order.len()],
            },
            order,
            gripper_open: open,
            gripper_closed: closed,
            header: Header::new(Time::ZERO, &config.state.base_frame),
            twist: Twist::default(),
        }
    }

    /// Fill the twist and the arm velocities from `cmd`, stamped `stamp` (the stamp of the state it answers).
    /// A control beyond its limit is sent at the limit; a non-finite one as zero.
    pub fn update(&mut self, cmd: &Command, stamp: Time) {
        for ((sent, &c), &max) in self.u.iter_mut().zip(cmd.u.iter()).zip(&self.u_max) {
            *sent = if c.is_finite() {
                c.clamp(-max, max)
            } else {
                0.0
            };
        }
        let u = self.u.as_slice();
        self.header.stamp = stamp;
        self.twist = twist_of(&self.base, &u[..self.nb]);
        for (slot, &j) in self.arm.data.iter_mut().zip(&self.order) {
            *slot = u[self.nb + j];
        }
    }

    /// Zero velocities for the base and the arm: what the watchdog sends.
    pub fn zero(&mut self) {
        self.twist = Twist::default();
        self.arm.data.iter_mut().for_each(|v| *v = 0.0);
    }

    /// The gripper's finger positions for an open or close command (None for hold, or a robot without one).
    pub fn gripper(&self, g: GripperCommand) -> Option<Float64MultiArray> {
        let data = match g {
            GripperCommand::Hold => return None,
            GripperCommand::Open => &self.gripper_open,
            GripperCommand::Close => &self.gripper_closed,
        };
        (!data.is_empty()).then(|| Float64MultiArray {
            layout: MultiArrayLayout::default(),
            data: data.clone(),
        })
    }
}

/// A robot's side: the latest command messages as one [`Command`].
pub struct CommandReader {
    base: BaseKind,
    nb: usize,
    order: Vec<usize>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// (open, closed) finger position
    gripper: Option<(f64, f64)>,
    command: Command,
}

impl CommandReader {
    pub fn new(model: &RobotModel, config: &Ros2Config) -> Self {
        CommandReader {
            base: model.base().clone(),
            nb: model.base().n_controls(),
            order: config.arm_command_order(model),
            lower: model.arm_joints().iter().map(|j| j.lower).collect(),
            upper: model.arm_joints().iter().map(|j| j.upper).collect(),
            gripper: model.gripper().map(|g| (g.open, g.closed)),
            command: Command::hold_at(&model.default_state(), model.nu()),
        }
    }

    /// A base twist; refused when not finite.
    pub fn twist(&mut self, t: &Twist) -> Result<(), String> {
        let v = [
            t.linear.x,
            t.linear.y,
            t.linear.z,
            t.angular.x,
            t.angular.y,
            t.angular.z,
        ];
        if v.iter().any(|v| !v.is_finite()) {
            return Err(format!(
                "cmd_vel refused: a twist with non-finite entries {v:?}"
            ));
        }
        controls_of(&self.base, t, &mut self.command.u.as_mut_slice()[..self.nb]);
        Ok(())
    }

    /// Arm joint velocities in the controller's order; refused unless one finite value per joint.
    pub fn arm(&mut self, m: &Float64MultiArray) -> Result<(), String> {
        if m.data.len() != self.order.len() {
            return Err(format!(
                "arm command refused: {} values for {} joints",
                m.data.len(),
                self.order.len()
            ));
        }
        if let Some(i) = m.data.iter().position(|v| !v.is_finite()) {
            return Err(format!("arm command refused: value {i} is {}", m.data[i]));
        }
        for (&v, &j) in m.data.iter().zip(&self.order) {
            self.command.u[self.nb + j] = v;
        }
        Ok(())
    }

    /// Finger positions: nearer closed than open is a close command. Taken once by the next `command`.
    pub fn gripper(&mut self, m: &Float64MultiArray) -> Result<(), String> {
        let Some((open, closed)) = self.gripper else {
            return Err("gripper command refused: the robot has no gripper".into());
        };
        if m.data.is_empty() || m.data.iter().any(|v| !v.is_finite()) {
            return Err(format!("gripper command refused: {:?}", m.data));
        }
        let mean = m.data.iter().sum::<f64>() / m.data.len() as f64;
        self.command.gripper = if (mean - closed).abs() < (mean - open).abs() {
            GripperCommand::Close
        } else {
            GripperCommand::Open
        };
        Ok(())
    }

    /// Zero velocities (a robot whose commands stopped coming).
    pub fn zero(&mut self) {
        self.command.u.fill(0.0);
    }

    /// The command for the next `dt` s from state `x`: the latest velocities, and as joint reference
    /// (`x_ref`, what a position-tracking arm follows) the state `x` moved by them for `dt`, within the
    /// joint limits; exactly the MPC's own reference for an arm whose joints integrate their velocities.
    /// A gripper event is handed out once.
    pub fn command(&mut self, x: &DVector<f64>, dt: f64) -> Command {
        let mut c = self.command.clone();
        c.x_ref.copy_from(x);
        for j in 0..self.lower.len() {
            let q = x[3 + j] + dt * c.u[self.nb + j];
            c.x_ref[3 + j] = q.clamp(self.lower[j], self.upper[j]);
        }
        self.command.gripper = GripperCommand::Hold;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_survives_the_messages_both_ways() {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        for robot in ["panda-diffdrive", "panda-omni"] {
            let model = RobotModel::resolve(robot, &robots).unwrap();
            let mut config = Ros2Config::default();
            config.joints.arm_order = model
                .arm_joints()
                .iter()
                .rev()
                .map(|j| j.name.clone())
                .collect();
            let x = model.default_state();
            let mut cmd = Command::hold_at(&x, model.nu());
            for (i, u) in cmd.u.iter_mut().enumerate() {
                *u = 0.1 * i as f64 - 0.35;
            }
            cmd.gripper = GripperCommand::Close;
            let mut out = CommandMessages::new(&model, &config);
            out.update(&cmd, Time::from_nanos(7));
            let mut back = CommandReader::new(&model, &config);
            back.twist(&out.twist).unwrap();
            back.arm(&out.arm).unwrap();
            back.gripper(&out.gripper(cmd.gripper).unwrap()).unwrap();
            let got = back.command(&x, 0.01);
            assert!(
                (&got.u - &cmd.u).amax() < 1e-14,
                "{robot}: {} vs {}",
                got.u,
                cmd.u
            );
            assert_eq!(got.gripper, GripperCommand::Close);
            let nb = model.base().n_controls();
            assert!((got.x_ref[4] - (x[4] + 0.01 * cmd.u[nb + 1])).abs() < 1e-15);
            // the gripper event is handed out once
            assert_eq!(back.command(&x, 0.01).gripper, GripperCommand::Hold);
            // beyond the limits: sent at the limit, NaN as zero
            let mut wild = cmd.clone();
            wild.u[nb] = 1e3;
            wild.u[nb + 1] = f64::NAN;
            out.update(&wild, Time::from_nanos(8));
            back.arm(&out.arm).unwrap();
            let limited = back.command(&x, 0.01);
            let vmax = model.arm_joints()[0].velocity * model.velocity_scale();
            assert_eq!((limited.u[nb], limited.u[nb + 1]), (vmax, 0.0));
            let mut short = out.arm.clone();
            short.data.pop();
            assert!(back
                .arm(&short)
                .unwrap_err()
                .contains("6 values for 7 joints"));
        }
    }
}
