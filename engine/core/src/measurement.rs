//! `Measurement`: what the robot (a simulator or a driver) reports after each tick. Every host hands
//! the same type to the runtime; the behaviour's conditions and the records read it as it is.
use nalgebra::DVector;

/// Contact between a robot link and something else, as reported by the robot's simulator or sensors.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Contact {
    pub robot_link: String,
    /// "world_object/link", e.g. "door/leaf" or "floor"; another robot link for a self-contact
    pub other: String,
    pub normal_force_n: f64,
}

/// Where the gripper's fingers are: at rest open or closed (closed on an object counts: the fingers
/// have stopped), or on their way after a command.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperState {
    /// at rest, open (also the state of a robot without a gripper)
    #[default]
    Open,
    /// at rest after a close command: fully closed, or stopped on what they hold
    Closed,
    /// moving after an open command
    Opening,
    /// moving after a close command
    Closing,
}

impl GripperState {
    /// "open", "closed", "opening" or "closing"
    pub fn as_str(self) -> &'static str {
        match self {
            GripperState::Open => "open",
            GripperState::Closed => "closed",
            GripperState::Opening => "opening",
            GripperState::Closing => "closing",
        }
    }
}

/// The measured state at time `t`.
#[derive(Clone, Debug, PartialEq)]
pub struct Measurement {
    /// time, s (the controller's clock: simulation time, or time since the run started)
    pub t: f64,
    /// whole-body state (x, y, theta, q_1..n), SI units
    pub x: DVector<f64>,
    /// joint angles of world objects by name, e.g. "door/hinge" -> rad
    pub world_joints: Vec<(String, f64)>,
    /// true while the gripper holds an object (the fingers closed on it, or a grasp constraint)
    pub grasped: bool,
    /// the fingers: at rest open / closed, or moving
    pub gripper: GripperState,
    pub contacts: Vec<Contact>,
}

impl Measurement {
    /// A robot at state `x` at time `t`: no world joints, gripper open, nothing grasped, no contacts.
    pub fn new(t: f64, x: DVector<f64>) -> Self {
        Measurement {
            t,
            x,
            world_joints: Vec::new(),
            grasped: false,
            gripper: GripperState::Open,
            contacts: Vec::new(),
        }
    }

    /// Copy `other` into `self`, reusing the buffers once they have grown (no allocation per tick).
    pub fn copy_from(&mut self, other: &Measurement) {
        self.t = other.t;
        if self.x.len() == other.x.len() {
            self.x.copy_from(&other.x);
        } else {
            self.x = other.x.clone();
        }
        self.world_joints.truncate(other.world_joints.len());
        for (i, (name, angle)) in other.world_joints.iter().enumerate() {
            match self.world_joints.get_mut(i) {
                Some(slot) => {
                    slot.0.clone_from(name);
                    slot.1 = *angle;
                }
                None => self.world_joints.push((name.clone(), *angle)),
            }
        }
        self.grasped = other.grasped;
        self.gripper = other.gripper;
        self.contacts.clone_from(&other.contacts);
    }
}
