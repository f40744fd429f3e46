//! What the engine checks of the simulator: its handshake against the robot model and world, and every measured
//! state (size, finite values, joints near their limits).
use nalgebra::DVector;
use wbmpc_core::model::{BaseKind, RobotModel};
use wbmpc_core::world::World;

use super::protocol::{Hello, StateMsg, PROTOCOL_VERSION};
use crate::backend::{MeasuredState, SimError};

/// Slack on joint positions reported by the simulator (its joint limits are soft constraints), rad;
/// the simulator checks the references it is sent with the same value.
const MEASURED_LIMIT_SLACK: f64 = wbmpc_core::model::JOINT_LIMIT_TOLERANCE_RAD;
/// Planar positions beyond this are not a robot on a floor any more, m.
const MEASURED_POSITION_MAX: f64 = 1.0e4;

/// Joint names and limits, base and world must agree between the engine and the simulator.
pub(super) fn check_hello(
    model: &RobotModel,
    world: &World,
    hello: &Hello,
) -> Result<(), SimError> {
    if hello.protocol != PROTOCOL_VERSION {
        return Err(SimError::Protocol(format!(
            "simulator speaks protocol {}, this engine {PROTOCOL_VERSION}; fix: use the sim/ directory of this checkout",
            hello.protocol
        )));
    }
    let mismatch = |what: String| Err(SimError::Mismatch(what));
    let engine = model.arm_joints();
    if engine.len() != hello.joints.arm.len() {
        return mismatch(format!(
            "the engine's robot '{}' has {} arm joints, the simulator's '{}' has {}",
            model.name(),
            engine.len(),
            hello.robot,
            hello.joints.arm.len()
        ));
    }
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()));
    for (i, (e, s)) in engine.iter().zip(&hello.joints.arm).enumerate() {
        if e.name != s.name {
            return mismatch(format!(
                "arm joint {i} is '{}' in the engine but '{}' in the simulator",
                e.name, s.name
            ));
        }
        if !close(e.lower, s.lower) || !close(e.upper, s.upper) {
            return mismatch(format!(
                "joint '{}' limits are [{}, {}] rad in the engine ({}) but [{}, {}] rad in the simulator ({})",
                e.name,
                e.lower,
                e.upper,
                model.urdf_path().display(),
                s.lower,
                s.upper,
                hello.urdf
            ));
        }
        if !close(e.velocity, s.velocity) {
            return mismatch(format!(
                "joint '{}' velocity limit is {} rad/s in the engine but {} rad/s in the simulator",
                e.name, e.velocity, s.velocity
            ));
        }
    }
    match model.base() {
        BaseKind::DiffDrive {
            wheel_radius,
            track_width,
        } => {
            if hello.base.kind != "diff-drive"
                || !close(*wheel_radius, hello.base.wheel_radius_m)
                || !close(*track_width, hello.base.track_width_m)
            {
                return mismatch(format!(
                    "the engine has a diff-drive base (R = {wheel_radius} m, L = {track_width} m), the simulator a \
                     '{}' base (R = {} m, L = {} m)",
                    hello.base.kind, hello.base.wheel_radius_m, hello.base.track_width_m
                ));
            }
            let limit = model.base_control_max()[0];
            if hello.base.wheel_speed_max_radps != Some(limit) {
                return mismatch(format!(
                    "the wheel speed limit is {limit} rad/s in the engine but {:?} in the simulator",
                    hello.base.wheel_speed_max_radps
                ));
            }
            let names: Vec<&str> = hello
                .joints
                .wheels
                .iter()
                .map(|w| w.name.as_str())
                .collect();
            let want: Vec<&str> = model.wheel_joints().iter().map(|s| s.as_str()).collect();
            if names != want {
                return mismatch(format!(
                    "wheel joints are {want:?} in the engine but {names:?} in the simulator"
                ));
            }
        }
        BaseKind::Omni => {
            if hello.base.kind != "omni" {
                return mismatch(format!(
                    "the engine has an omni base, the simulator a '{}' base",
                    hello.base.kind
                ));
            }
        }
    }
    if hello.nx != model.nx() || hello.nu != model.nu() {
        return mismatch(format!(
            "state/control sizes are {}/{} in the engine but {}/{} in the simulator",
            model.nx(),
            model.nu(),
            hello.nx,
            hello.nu
        ));
    }
    if hello.ee_link != model.ee_link() {
        return mismatch(format!(
            "end effector is '{}' in the engine but '{}' in the simulator",
            model.ee_link(),
            hello.ee_link
        ));
    }
    let want: Vec<&str> = world.joint_names();
    let have: Vec<&str> = hello.world.joints.iter().map(|j| j.name.as_str()).collect();
    if hello.world.name != world.name || want != have {
        return mismatch(format!(
            "world '{}' with joints {want:?} in the engine but '{}' with {have:?} in the simulator",
            world.name, hello.world.name
        ));
    }
    Ok(())
}

/// Refuse a measured state that is not a robot on a floor: wrong size, NaN/inf, joints far outside their limits.
pub(super) fn validate_state(model: &RobotModel, s: StateMsg) -> Result<MeasuredState, SimError> {
    let nx = model.nx();
    if s.x.len() != nx {
        return Err(SimError::InvalidState(format!(
            "state has {} entries, the robot has {nx}",
            s.x.len()
        )));
    }
    if !s.t.is_finite() {
        return Err(SimError::InvalidState(format!("time is {}", s.t)));
    }
    if let Some(i) = s.x.iter().position(|v| !v.is_finite()) {
        return Err(SimError::InvalidState(format!(
            "state entry {i} is {}",
            s.x[i]
        )));
    }
    if s.x[0].abs() > MEASURED_POSITION_MAX || s.x[1].abs() > MEASURED_POSITION_MAX {
        return Err(SimError::InvalidState(format!(
            "base position ({}, {}) m is out of range",
            s.x[0], s.x[1]
        )));
    }
    for (j, joint) in model.arm_joints().iter().enumerate() {
        let q = s.x[3 + j];
        if q < joint.lower - MEASURED_LIMIT_SLACK || q > joint.upper + MEASURED_LIMIT_SLACK {
            return Err(SimError::InvalidState(format!(
                "joint '{}' at {q} rad is outside its limits [{}, {}]",
                joint.name, joint.lower, joint.upper
            )));
        }
    }
    for (name, angle) in &s.world_joints {
        if !angle.is_finite() {
            return Err(SimError::InvalidState(format!(
                "world joint '{name}' is {angle}"
            )));
        }
    }
    if let Some(c) = s.contacts.iter().find(|c| !c.normal_force_n.is_finite()) {
        return Err(SimError::InvalidState(format!(
            "contact force on '{}' is {}",
            c.robot_link, c.normal_force_n
        )));
    }
    Ok(MeasuredState {
        t: s.t,
        x: DVector::from_vec(s.x),
        world_joints: s.world_joints.into_iter().collect(),
        grasped: s.grasped,
        gripper: s.gripper,
        contacts: s.contacts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use std::path::Path;

    fn model() -> RobotModel {
        let toml =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots/panda-diffdrive.toml");
        RobotModel::load(&toml).unwrap()
    }

    fn state(x: Vec<f64>) -> StateMsg {
        StateMsg {
            t: 0.5,
            x,
            world_joints: BTreeMap::new(),
            grasped: false,
            gripper: Default::default(),
            contacts: Vec::new(),
        }
    }

    #[test]
    fn measured_states_are_validated() {
        let m = model();
        let good: Vec<f64> = m.default_state().iter().copied().collect();
        let ok = validate_state(&m, state(good.clone())).unwrap();
        assert_eq!(ok.x.as_slice(), good.as_slice());
        let cases: Vec<(Vec<f64>, &str)> = vec![
            (good[..9].to_vec(), "9 entries"),
            (
                {
                    let mut x = good.clone();
                    x[2] = f64::NAN;
                    x
                },
                "entry 2",
            ),
            (
                {
                    let mut x = good.clone();
                    x[0] = 1e9;
                    x
                },
                "out of range",
            ),
            (
                {
                    let mut x = good.clone();
                    x[3 + 3] = 0.3;
                    x
                },
                "panda_joint4",
            ),
        ];
        for (x, needle) in cases {
            let err = validate_state(&m, state(x)).unwrap_err();
            assert!(
                matches!(err, SimError::InvalidState(_)) && err.to_string().contains(needle),
                "{err}"
            );
        }
        let mut s = state(good.clone());
        s.world_joints.insert("door/hinge".into(), f64::INFINITY);
        assert!(validate_state(&m, s)
            .unwrap_err()
            .to_string()
            .contains("door/hinge"));
        let mut s = state(good);
        s.t = f64::NAN;
        assert!(matches!(
            validate_state(&m, s),
            Err(SimError::InvalidState(_))
        ));
    }
}
