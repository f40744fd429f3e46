//! The optimal control problem: tasks, the weight matrix, per-horizon parameters, residuals, constraints
//! and distance fields, and the Gauss-Newton linearisation into an OCP QP.
pub mod horizon;
pub mod problem;
pub mod residuals;
pub mod tasks;
pub mod weights;

pub use horizon::HorizonParams;
pub use problem::{Ocp, OcpError, OcpSettings, Trajectory};
pub use tasks::{OrientationError, TaskId, TaskKind, TaskReference, TaskSpec};
pub use weights::{BadWeight, WeightMatrix};
