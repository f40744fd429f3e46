//! wbmpc-runtime: the engine as a library. A [`Session`] is built once from a robot model, a world, a
//! behaviour (a compiled Rhai plan, or another [`ParamSource`]) and [`SessionSettings`]; a host then
//! calls it once per tick:
//! ```text
//! session.prepare(t)                          // before the measurement: sample the plan, linearise
//! let out = session.feedback(&measurement)?;  // the QP at the measured state -> command + TickRecord
//! robot.apply(&out.command)                   // a simulator, a driver, a ROS 2 topic
//! ```
//! [`run_to_end`] is that loop over a [`SimBackend`](wbmpc_sim::SimBackend), shared by the CLI, the
//! experiments, the tests and the examples. [`RunMetrics`] summarise a run's records.
pub mod collision;
pub mod contacts;
pub mod controller;
pub mod diagnose;
pub mod door;
pub mod metrics;
pub mod project;
pub mod run;
pub mod session;
pub mod settings;
pub mod source;
pub mod tick_record;

pub use collision::CollisionWorld;
pub use controller::Controller;
pub use metrics::RunMetrics;
pub use project::{Project, ProjectError};
pub use run::{run_to_end, signal_name, Push, RunError, RunOptions, RunOutcome, StopRequest};
pub use session::{Session, SessionError, TickOutput};
pub use settings::{ControllerKind, QpSolver, SessionSettings, SettingsError};
pub use source::{ParamSource, PlanSource, ReachTarget, SourceEvent};
pub use tick_record::{Diagnostic, Level, TickRecord};

pub use wbmpc_core::{Command, Contact, GripperCommand, Measurement};
