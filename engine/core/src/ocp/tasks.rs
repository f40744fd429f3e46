//! Tasks: the named residuals of the cost (paper eq. 6), each with its own diagonal Q, and the
//! per-knot references they track. A `TaskSet` is fixed when a controller is built; what changes every
//! tick is `HorizonParams` (weights W[i, k] and references per knot).
use nalgebra::{DVector, Isometry3, Vector2};

/// Index of a task in its `TaskSet`, resolved from the name once.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TaskId(pub usize);

/// How the end-effector orientation error is measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrientationError {
    /// the paper's eq. 7 scalar 0.5 tr(I - Rref^T R): zero slope at the target (needs LM damping)
    Trace,
    /// the rotation vector log(Rref^T R) (3 components): well-conditioned near the target
    RotationVector,
}

/// What a task measures.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum TaskKind {
    /// EE position (3) + orientation error (1 for trace, 3 for rotation vector), world frame
    EePose { orientation: OrientationError },
    /// EE position only (3)
    EePosition,
    /// base (x, y) in the world (2)
    BasePosition,
    /// base heading theta (1)
    BaseHeading,
    /// wheel speeds (2, diff-drive) or base velocities (3, omni): the paper's "lock the base" task
    WheelVelocity,
    /// arm joint positions (n)
    Posture,
}

impl TaskKind {
    /// Residual dimension for a robot with `n_arm` arm joints and `n_base_u` base controls.
    pub fn residual_dim(&self, n_arm: usize, n_base_u: usize) -> usize {
        match self {
            TaskKind::EePose {
                orientation: OrientationError::Trace,
            } => 4,
            TaskKind::EePose {
                orientation: OrientationError::RotationVector,
            } => 6,
            TaskKind::EePosition => 3,
            TaskKind::BasePosition => 2,
            TaskKind::BaseHeading => 1,
            TaskKind::WheelVelocity => n_base_u,
            TaskKind::Posture => n_arm,
        }
    }
}

/// One task of the cost: a name, what it measures, and its diagonal Q (one entry per residual component).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TaskSpec {
    pub name: String,
    pub kind: TaskKind,
    /// diagonal of Q_i, each >= 0 (PSD); length = residual dimension
    pub q_diag: Vec<f64>,
}

/// The reference a task tracks at one knot.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskReference {
    /// EE pose in the world (`EePose`, `EePosition` use its translation only)
    Pose(Isometry3<f64>),
    /// EE pose relative to the base (`base_from_ref`): it moves with the base, so the residual
    /// depends on the base state too (a carry pose, an arm-only skill)
    PoseInBase(Isometry3<f64>),
    /// base position in the world
    Position2(Vector2<f64>),
    /// base heading, rad
    Heading(f64),
    /// wheel speeds / base velocities
    Velocity(DVector<f64>),
    /// arm joint positions
    Posture(DVector<f64>),
}

impl TaskReference {
    /// The world pose of an EE reference for the whole-body state `x` (x, y, theta, q...): the pose
    /// itself, or a base-relative one placed on the base at `x`. None for other references.
    pub fn world_pose(&self, x: &[f64]) -> Option<Isometry3<f64>> {
        match self {
            TaskReference::Pose(p) => Some(*p),
            TaskReference::PoseInBase(p) => {
                let get = |i: usize| x.get(i).copied().unwrap_or(0.0);
                Some(crate::model::world_from_base(get(0), get(1), get(2)) * p)
            }
            _ => None,
        }
    }
}

/// A finite reference of the right variant for `kind` (used to preallocate parameters).
pub fn placeholder_reference(
    kind: &TaskKind,
    _n_arm: usize,
    n_base_u: usize,
    ready_pose: &DVector<f64>,
) -> TaskReference {
    match kind {
        TaskKind::EePose { .. } | TaskKind::EePosition => {
            TaskReference::Pose(Isometry3::identity())
        }
        TaskKind::BasePosition => TaskReference::Position2(Vector2::zeros()),
        TaskKind::BaseHeading => TaskReference::Heading(0.0),
        TaskKind::WheelVelocity => TaskReference::Velocity(DVector::zeros(n_base_u)),
        TaskKind::Posture => TaskReference::Posture(ready_pose.clone()),
    }
}
