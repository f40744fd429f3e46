//! The kinematic simulator: integrates the engine's own whole-body model exactly (RK4 with substeps).
//! No physics, no Python: the default backend for tests and benchmarks.
use crate::backend::{Command, GripperCommand, MeasuredState, SimBackend, SimError};
use nalgebra::DVector;
use std::sync::Arc;
use wbmpc_core::model::{Rk4Workspace, RobotModel};

pub struct KinematicSim {
    model: Arc<RobotModel>,
    ws: Rk4Workspace,
    x: DVector<f64>,
    t: f64,
    substeps: usize,
    grasped: bool,
    /// world joints (e.g. a door angle) are not simulated here: reported as given
    world_joints: Vec<(String, f64)>,
}

impl KinematicSim {
    /// `substeps` RK4 steps per command (default in the CLI: 10).
    pub fn new(model: Arc<RobotModel>, substeps: usize) -> Self {
        let x = model.default_state();
        KinematicSim {
            ws: Rk4Workspace::new(&model),
            model,
            x,
            t: 0.0,
            substeps: substeps.max(1),
            grasped: false,
            world_joints: Vec::new(),
        }
    }

    pub fn set_world_joints(&mut self, joints: Vec<(String, f64)>) {
        self.world_joints = joints;
    }

    fn measured(&self) -> MeasuredState {
        MeasuredState {
            t: self.t,
            x: self.x.clone(),
            world_joints: self.world_joints.clone(),
            grasped: self.grasped,
            contacts: Vec::new(),
        }
    }
}

impl SimBackend for KinematicSim {
    fn name(&self) -> &'static str {
        "kinematic"
    }

    fn reset(&mut self, x0: &DVector<f64>) -> Result<MeasuredState, SimError> {
        if x0.len() != self.model.nx() || x0.iter().any(|v| !v.is_finite()) {
            return Err(SimError::InvalidState(format!(
                "reset state must have {} finite entries",
                self.model.nx()
            )));
        }
        self.x.copy_from(x0);
        self.t = 0.0;
        self.grasped = false;
        Ok(self.measured())
    }

    fn step(&mut self, cmd: &Command, dt: f64) -> Result<MeasuredState, SimError> {
        if cmd.u.len() != self.model.nu() {
            return Err(SimError::InvalidCommand(format!(
                "command has {} controls, the robot has {}",
                cmd.u.len(),
                self.model.nu()
            )));
        }
        if let Some(i) = cmd.u.iter().position(|v| !v.is_finite()) {
            return Err(SimError::InvalidCommand(format!(
                "control {i} is {}",
                cmd.u[i]
            )));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SimError::InvalidCommand(format!(
                "step dt = {dt} s must be > 0"
            )));
        }
        // the joints cannot pass their limits: clamp like a real arm's end stops
        let x = self.model.integrate(
            self.x.as_slice(),
            cmd.u.as_slice(),
            dt,
            self.substeps,
            &mut self.ws,
        );
        self.x.copy_from(&x);
        for (j, joint) in self.model.arm_joints().iter().enumerate() {
            self.x[3 + j] = self.x[3 + j].clamp(joint.lower, joint.upper);
        }
        self.t += dt;
        // there is nothing to grasp here (no objects, no fingers): closing the gripper holds nothing,
        // so `grasped()` means the same as in pybullet, where it is true only with an object held
        if cmd.gripper != GripperCommand::Hold {
            self.grasped = false;
        }
        Ok(self.measured())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closing_the_gripper_grasps_nothing_without_objects() {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        let model = Arc::new(RobotModel::resolve("panda-diffdrive", &robots).unwrap());
        let mut sim = KinematicSim::new(model.clone(), 2);
        let x0 = model.default_state();
        sim.reset(&x0).unwrap();
        let mut cmd = Command::hold_at(&x0, model.nu());
        cmd.gripper = GripperCommand::Close;
        for _ in 0..10 {
            assert!(!sim.step(&cmd, 0.01).unwrap().grasped);
        }
    }
}
