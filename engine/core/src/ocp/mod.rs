//! The optimal control problem: tasks, the weight matrix, per-horizon parameters, constraints and
//! distance fields.
pub mod horizon;
pub mod tasks;
pub mod weights;

pub use horizon::HorizonParams;
pub use tasks::{OrientationError, TaskId, TaskKind, TaskReference, TaskSpec};
pub use weights::{BadWeight, WeightMatrix};
