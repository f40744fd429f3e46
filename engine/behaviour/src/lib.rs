//! wbmpc-behaviour: Rhai behaviour scripts. A script runs once (under a budget) and declares stages
//! of tasks, weights and reference keypoints; `BehaviourEngine` validates that into a numeric `Plan`,
//! `PlanRunner` samples it into the solver's per-horizon parameters each tick (no Rhai there),
//! `PlanWatcher` recompiles on edits for hot reload, and `check_file` / `api_reference` serve the CLI.
mod api;
mod check;
mod compile;
mod constants;
mod context;
mod defs;
mod error;
mod plan;
mod resolver;
mod runner;
mod session;
mod suggest;
mod watch;

pub use api::{api_docs, api_reference, ApiDoc};
pub use check::{check_file, CheckReport, StageSummary};
pub use compile::BehaviourEngine;
pub use context::{FrameSource, RobotInfo, ScriptContext, ScriptLimits, StaticFrames};
pub use error::{Origin, ScriptError, ScriptErrorKind};
pub use plan::{
    Condition, EndRule, GripperCommand, OnTimeout, Plan, Reference, Segment, SegmentKind, Stage,
    StageTask, Track, WeightSchedule,
};
pub use resolver::{Manifest, API_VERSION};
pub use runner::ShapeMismatch;
pub use runner::{Observation, PlanRunner, StageEvent, SwapMode};
pub use watch::{PlanWatcher, WatchEvent};
