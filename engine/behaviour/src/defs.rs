//! Script-side values: what the registered functions build while a behaviour script runs (poses,
//! tracks, tasks, conditions, stages). They are checked as they are made, so errors point at the
//! call; `compile` turns a finished `BehaviourDef` into a numeric `Plan`.
use crate::error::Origin;
use crate::plan::{Condition, GripperCommand, OnTimeout, Reference, WeightSchedule};
use nalgebra::{Isometry3, Unit, Vector2, Vector3};
use wbmpc_core::ocp::{OrientationError, TaskKind};

/// A keypoint value as written in a script, before it is given to a task.
#[derive(Clone, Debug, PartialEq)]
pub enum KeyValue {
    Pose(Isometry3<f64>),
    Vec3(Vector3<f64>),
    Vec2(Vector2<f64>),
    Num(f64),
    /// one angle per arm joint (a posture)
    Joints(Vec<f64>),
}

impl KeyValue {
    pub fn type_name(&self) -> &'static str {
        match self {
            KeyValue::Pose(_) => "Pose",
            KeyValue::Vec3(_) => "Vec3",
            KeyValue::Vec2(_) => "Vec2",
            KeyValue::Num(_) => "number",
            KeyValue::Joints(_) => "joint array",
        }
    }
    /// The position a keypoint stands for (for timing a path by speed), if it has one.
    pub fn position(&self) -> Option<Vector3<f64>> {
        match self {
            KeyValue::Pose(p) => Some(p.translation.vector),
            KeyValue::Vec3(v) => Some(*v),
            KeyValue::Vec2(v) => Some(Vector3::new(v.x, v.y, 0.0)),
            KeyValue::Num(_) | KeyValue::Joints(_) => None,
        }
    }
}

/// One segment of a script track.
#[derive(Clone, Debug, PartialEq)]
pub enum SegDef {
    LineTo(KeyValue),
    LineBy(Vector3<f64>),
    Arc {
        point: Vector3<f64>,
        axis: Unit<Vector3<f64>>,
        angle: f64,
    },
    /// the position turns about the axis, the orientation stays
    Circle {
        point: Vector3<f64>,
        axis: Unit<Vector3<f64>>,
        angle: f64,
    },
    Wait,
}

/// `Track` in scripts: a start (None = measured at stage start) and timed segments; `in_base`:
/// the values are relative to the robot's base and move with it (EE tasks only).
#[derive(Clone, Debug, PartialEq)]
pub struct TrackDef {
    pub start: Option<KeyValue>,
    pub segments: Vec<(f64, SegDef)>,
    pub in_base: bool,
}

/// The marker returned by `previous()`: continue the previous stage's reference of the same task.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PreviousRef;

#[derive(Clone, Debug)]
pub enum RefDef {
    Ref(Reference),
    Previous,
}

/// `Task` in scripts.
#[derive(Clone, Debug)]
pub struct TaskDef {
    pub name: String,
    pub kind: TaskKind,
    pub reference: RefDef,
    pub weight: WeightSchedule,
    /// explicit Q diagonal (None = default 10 per component)
    pub q: Option<Vec<f64>>,
    pub origin: Origin,
}

impl TaskDef {
    pub fn set_orientation(&mut self, orientation: OrientationError) {
        if let TaskKind::EePose { .. } = self.kind {
            self.kind = TaskKind::EePose { orientation };
        }
    }
}

/// `Condition` in scripts; EE / base error conditions find their task when the stage is built.
#[derive(Clone, Debug, PartialEq)]
pub enum CondDef {
    EeError {
        position_m: f64,
        rotation_rad: f64,
        moving: bool,
    },
    BaseError {
        m: f64,
    },
    Plain(Condition),
    All(Vec<CondDef>),
    Any(Vec<CondDef>),
    Not(Box<CondDef>),
}

/// `start: when(condition, timeout)`.
#[derive(Clone, Debug, PartialEq)]
pub struct StartWhen {
    pub condition: CondDef,
    pub timeout: f64,
}

/// Gripper events for `on_start` / `on_end`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EventDef(pub GripperCommand);

#[derive(Clone, Debug)]
pub enum StartDef {
    Time(f64),
    When(StartWhen),
}

/// One `b.stage(name, #{...})` call, its keys already type-checked.
#[derive(Clone, Debug)]
pub struct StageDef {
    pub name: String,
    pub start: Option<StartDef>,
    pub duration: Option<f64>,
    pub until: Option<CondDef>,
    /// ends the behaviour as failed once it holds
    pub abort_when: Option<CondDef>,
    pub timeout: Option<f64>,
    pub on_timeout: OnTimeout,
    pub tasks: Vec<TaskDef>,
    pub on_start: Vec<GripperCommand>,
    pub on_end: Vec<GripperCommand>,
    pub manipulability: Option<f64>,
    /// world obstacles the collision constraints leave out in this stage
    pub allow_contact: Vec<String>,
    /// the MPC estimates and compensates the arm joints' velocity offsets in this stage
    pub reject_disturbances: bool,
    pub origin: Origin,
    /// where each key of the stage map was written, for messages about that key
    pub key_origins: Vec<(String, Origin)>,
}

impl StageDef {
    pub fn key_origin(&self, key: &str) -> Origin {
        self.key_origins
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, o)| o.clone())
            .unwrap_or_else(|| self.origin.clone())
    }
}

/// `Behaviour` in scripts: what `behaviour(name)` returns and `b.stage(...)` fills.
#[derive(Clone, Debug)]
pub struct BehaviourDef {
    pub name: String,
    pub stages: Vec<StageDef>,
    pub manipulability: f64,
    pub origin: Origin,
}

/// Default weight of the manipulability term in every stage (`b.manipulability(w)` changes it).
pub const DEFAULT_MANIPULABILITY: f64 = 0.01;
/// Default Q diagonal entry of every task (Q = 10 I; `.q(...)` changes it).
pub const DEFAULT_Q: f64 = 10.0;
