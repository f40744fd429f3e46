//! The kinematic simulator: integrates the engine's own whole-body model exactly (RK4 with substeps).
//! No physics, no Python: the default backend for tests and benchmarks. The fingers take their
//! travel time to open or close, and closing holds an object only where the world has one within
//! reach of the EE (a door handle); objects do not move.
use crate::backend::{Command, GripperCommand, GripperState, MeasuredState, SimBackend, SimError};
use nalgebra::{DVector, Isometry3, Vector3};
use std::sync::Arc;
use wbmpc_core::model::{Rk4Workspace, RobotModel};
use wbmpc_core::world::World;

/// Something the kinematic simulator's gripper can hold: a bar along the x axis of its frame (a
/// door handle's grasp frame), held when the EE point is within `tolerance_m` of it as the fingers
/// finish closing (the same test as pybullet's grasp of the handle).
#[derive(Clone, Debug, PartialEq)]
pub struct Graspable {
    pub name: String,
    pub world_from_object: Isometry3<f64>,
    /// half the bar's graspable length along the frame's x axis, m (0 for a point)
    pub half_length_m: f64,
    pub tolerance_m: f64,
}

impl Graspable {
    /// The world's graspable objects at its start: the door handle, if it has a door.
    pub fn of_world(world: &World) -> Vec<Graspable> {
        let Some(door) = &world.door else {
            return Vec::new();
        };
        vec![Graspable {
            name: "door/handle".into(),
            world_from_object: door.world_from_handle(door.initial_angle_rad),
            half_length_m: (0.5 * door.handle_length_m - 2.0 * door.handle_radius_m).max(0.0),
            tolerance_m: door.grasp_tolerance_m,
        }]
    }

    /// Distance from a world point to the bar, m.
    pub fn distance_m(&self, p: &Vector3<f64>) -> f64 {
        let local = self.world_from_object.inverse_transform_point(&(*p).into());
        let along = local.x.clamp(-self.half_length_m, self.half_length_m);
        (local.coords - Vector3::new(along, 0.0, 0.0)).norm()
    }
}

pub struct KinematicSim {
    model: Arc<RobotModel>,
    ws: Rk4Workspace,
    x: DVector<f64>,
    t: f64,
    substeps: usize,
    grasped: bool,
    gripper: GripperState,
    /// seconds the fingers still move
    finger_travel_s: f64,
    graspables: Vec<Graspable>,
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
            gripper: GripperState::Open,
            finger_travel_s: 0.0,
            graspables: Vec::new(),
            world_joints: Vec::new(),
        }
    }

    pub fn set_world_joints(&mut self, joints: Vec<(String, f64)>) {
        self.world_joints = joints;
    }

    /// Put the robot in `world`: its joints reported where the world file starts them (they are not
    /// simulated) and its graspable objects (`Graspable::of_world`).
    pub fn set_world(&mut self, world: &World) {
        self.world_joints = world.initial_joints().as_slice().to_vec();
        self.graspables = Graspable::of_world(world);
    }

    /// What the gripper can hold (none by default: closing then holds nothing).
    pub fn set_graspables(&mut self, graspables: Vec<Graspable>) {
        self.graspables = graspables;
    }

    /// Fingers: a command starts them moving for the gripper's travel time (a robot without a
    /// gripper ignores it); as they finish closing they hold an object within tolerance of the EE.
    fn step_fingers(&mut self, command: GripperCommand, dt: f64) {
        let Some(travel) = self.model.gripper().map(|g| g.travel_time_s()) else {
            return;
        };
        match command {
            GripperCommand::Close
                if !matches!(self.gripper, GripperState::Closed | GripperState::Closing) =>
            {
                self.gripper = GripperState::Closing;
                self.finger_travel_s = travel;
            }
            GripperCommand::Open
                if !matches!(self.gripper, GripperState::Open | GripperState::Opening) =>
            {
                self.gripper = GripperState::Opening;
                self.finger_travel_s = travel;
                self.grasped = false;
            }
            _ => {}
        }
        if matches!(self.gripper, GripperState::Closing | GripperState::Opening) {
            self.finger_travel_s -= dt;
            if self.finger_travel_s <= 1e-9 {
                self.finger_travel_s = 0.0;
                if self.gripper == GripperState::Closing {
                    self.gripper = GripperState::Closed;
                    let ee = self
                        .model
                        .world_from_ee(self.x.as_slice())
                        .translation
                        .vector;
                    self.grasped = self
                        .graspables
                        .iter()
                        .any(|g| g.distance_m(&ee) <= g.tolerance_m);
                } else {
                    self.gripper = GripperState::Open;
                }
            }
        }
    }

    fn measured(&self) -> MeasuredState {
        MeasuredState {
            t: self.t,
            x: self.x.clone(),
            world_joints: self.world_joints.clone(),
            grasped: self.grasped,
            gripper: self.gripper,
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
        self.gripper = GripperState::Open;
        self.finger_travel_s = 0.0;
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
        self.step_fingers(cmd.gripper, dt);
        Ok(self.measured())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panda() -> Arc<RobotModel> {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        Arc::new(RobotModel::resolve("panda-diffdrive", &robots).unwrap())
    }

    /// Steps `cmd` once with `first` as its gripper command, then with Hold, for `seconds`; the
    /// gripper states seen and the time the fingers came to rest.
    fn run(
        sim: &mut KinematicSim,
        x0: &DVector<f64>,
        first: GripperCommand,
        seconds: f64,
    ) -> (Vec<GripperState>, bool) {
        let mut cmd = Command::hold_at(x0, sim.model.nu());
        cmd.gripper = first;
        let mut seen = Vec::new();
        let mut grasped = false;
        for _ in 0..(seconds / 0.01).round() as usize {
            let m = sim.step(&cmd, 0.01).unwrap();
            cmd.gripper = GripperCommand::Hold;
            seen.push(m.gripper);
            grasped = m.grasped;
        }
        (seen, grasped)
    }

    #[test]
    fn closing_the_gripper_grasps_nothing_without_objects() {
        let model = panda();
        let mut sim = KinematicSim::new(model.clone(), 2);
        let x0 = model.default_state();
        sim.reset(&x0).unwrap();
        let (seen, grasped) = run(&mut sim, &x0, GripperCommand::Close, 1.0);
        assert!(!grasped);
        assert_eq!(*seen.last().unwrap(), GripperState::Closed);
    }

    /// A kinematic sim at the default state with a cup `offset_m` beside the EE (along the EE's y axis),
    /// `half_length_m` long each way, grasped within 3 cm; and that state.
    fn sim_with_cup(
        model: &Arc<RobotModel>,
        offset_m: f64,
        half_length_m: f64,
    ) -> (KinematicSim, DVector<f64>) {
        let mut sim = KinematicSim::new(model.clone(), 2);
        let x0 = model.default_state();
        let ee = model.world_from_ee(x0.as_slice());
        sim.set_graspables(vec![Graspable {
            name: "cup".into(),
            world_from_object: ee * Isometry3::translation(0.0, offset_m, 0.0),
            half_length_m,
            tolerance_m: 0.03,
        }]);
        sim.reset(&x0).unwrap();
        (sim, x0)
    }

    #[test]
    fn the_fingers_take_their_travel_time_and_hold_an_object_at_the_ee() {
        let model = panda();
        let travel = model.gripper().unwrap().travel_time_s();
        assert!((travel - 0.2).abs() < 1e-9, "0.04 m at 0.2 m/s: {travel}");
        let (mut sim, x0) = sim_with_cup(&model, 0.01, 0.0);
        let (seen, grasped) = run(&mut sim, &x0, GripperCommand::Close, 0.5);
        let closing = seen.iter().filter(|s| **s == GripperState::Closing).count();
        assert_eq!(closing, 19, "{seen:?}");
        assert!(grasped);
        let (seen, grasped) = run(&mut sim, &x0, GripperCommand::Open, 0.5);
        assert!(!grasped, "opening lets go at once");
        assert_eq!(
            seen.iter().filter(|s| **s == GripperState::Opening).count(),
            19
        );
        assert_eq!(*seen.last().unwrap(), GripperState::Open);
    }

    #[test]
    fn an_object_out_of_reach_is_not_held() {
        let model = panda();
        let (mut sim, x0) = sim_with_cup(&model, 0.1, 0.05);
        assert!(!run(&mut sim, &x0, GripperCommand::Close, 0.5).1);
    }
}
