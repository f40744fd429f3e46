//! `TickRecord`: one control tick as the session saw it, the one per-tick record of wbmpc. The recorder
//! writes it as it is, the metrics summarise it, the reader rebuilds it from an MCAP file.
use serde::{Deserialize, Serialize};
use wbmpc_core::qp::QpStatus;
use wbmpc_core::solver::ControlMode;
use wbmpc_core::{Contact, GripperCommand};

/// How much a diagnostic matters (the levels of foxglove.Log: debug 1 .. fatal 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    Debug,
    Info,
    Warning,
    Error,
}

impl Level {
    /// foxglove.Log's level number (1 debug, 2 info, 3 warning, 4 error)
    pub fn foxglove(self) -> u8 {
        match self {
            Level::Debug => 1,
            Level::Info => 2,
            Level::Warning => 3,
            Level::Error => 4,
        }
    }
    /// the level of foxglove.Log's number (5, fatal, is an error here; unknown numbers are info)
    pub fn from_foxglove(n: u8) -> Level {
        match n {
            1 => Level::Debug,
            3 => Level::Warning,
            4 | 5 => Level::Error,
            _ => Level::Info,
        }
    }
    /// "debug", "info", "warning" or "error"
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Debug => "debug",
            Level::Info => "info",
            Level::Warning => "warning",
            Level::Error => "error",
        }
    }
}

/// One line a person can act on, raised at time `t` (s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnostic {
    pub t: f64,
    pub level: Level,
    pub message: String,
}

impl std::fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "t = {:.2} s: {}", self.t, self.message)
    }
}

/// One control tick.
#[derive(Clone, Debug, PartialEq)]
pub struct TickRecord {
    /// time of the measurement the tick acted on, s
    pub t: f64,
    /// measured whole-body state (x, y, theta, q...)
    pub x: Vec<f64>,
    /// control sent this tick
    pub u: Vec<f64>,
    pub gripper: GripperCommand,
    /// world_from_ee translation, m
    pub ee_position: [f64; 3],
    /// the EE position reference at knot 0, when an EE task is weighted there
    pub ee_reference: Option<[f64; 3]>,
    /// base (x, y) reference at knot 0, when a base-position task is weighted there
    pub base_reference: Option<[f64; 2]>,
    /// the EE position reference at every knot 0..N of the first EE task weighted anywhere on the
    /// horizon (empty without one), world frame, m
    pub ee_reference_path: Vec<[f64; 3]>,
    /// the base (x, y) reference at every knot of the first base-position task weighted anywhere on
    /// the horizon (empty without one), m
    pub base_reference_path: Vec<[f64; 2]>,
    pub manipulability: f64,
    pub base_speed_mps: f64,
    /// smallest distance between the robot's collision shapes and the world's obstacles, m (+inf
    /// without obstacles)
    pub clearance_m: f64,
    /// the pair at `clearance_m` and its margin, e.g. "base_link[0] and 'table', margin 0.005 m"
    /// (empty without one)
    pub clearance_pair: String,
    /// preparation (sampling and linearising) of this tick, before the measurement, ms
    pub prepare_ms: f64,
    /// measurement to command: the QP at the measured state and the command, ms
    pub feedback_ms: f64,
    /// the controller's own work of this tick: the last linearisation and the QP (and the damping
    /// adaptation when a host calls `tick`; after a split tick it runs after the command), ms
    pub solve_ms: f64,
    /// the QP solve alone, ms
    pub qp_ms: f64,
    pub qp_iterations: usize,
    /// the Levenberg-Marquardt term this tick's linearisation used (0 for controllers without one)
    pub lm_damping: f64,
    /// None when no QP was attempted (a safe stop, a refused state)
    pub qp_status: Option<QpStatus>,
    pub mode: ControlMode,
    /// a tick of the run's own safe stop (after a signal or a simulator fault): no controller ran
    pub run_stop: bool,
    pub stage: String,
    /// the active plan's content hash (empty for sources without plans)
    pub plan_version: String,
    /// world joint angles as measured, e.g. ("door/hinge", 0.3)
    pub world_joints: Vec<(String, f64)>,
    pub grasped: bool,
    pub contacts: Vec<Contact>,
    /// obstacles the stage running now lets the robot touch (`allow_contact`)
    pub allowed_contacts: Vec<String>,
    /// W[i, k] of this tick, row-major by task (n_tasks x n_knots)
    pub weights: Vec<f64>,
    pub task_costs: Vec<f64>,
    /// predicted states x_0..x_N flattened (empty if the controller has no horizon)
    pub predicted_x: Vec<f64>,
    /// diagnostics raised in this tick
    pub diagnostics: Vec<Diagnostic>,
}

impl Default for TickRecord {
    fn default() -> Self {
        TickRecord {
            t: 0.0,
            x: Vec::new(),
            u: Vec::new(),
            gripper: GripperCommand::Hold,
            ee_position: [0.0; 3],
            ee_reference: None,
            base_reference: None,
            ee_reference_path: Vec::new(),
            base_reference_path: Vec::new(),
            manipulability: f64::NAN,
            base_speed_mps: 0.0,
            clearance_m: f64::INFINITY,
            clearance_pair: String::new(),
            prepare_ms: 0.0,
            feedback_ms: 0.0,
            solve_ms: 0.0,
            qp_ms: 0.0,
            qp_iterations: 0,
            lm_damping: 0.0,
            qp_status: None,
            mode: ControlMode::Tracking,
            run_stop: false,
            stage: String::new(),
            plan_version: String::new(),
            world_joints: Vec::new(),
            grasped: false,
            contacts: Vec::new(),
            allowed_contacts: Vec::new(),
            weights: Vec::new(),
            task_costs: Vec::new(),
            predicted_x: Vec::new(),
            diagnostics: Vec::new(),
        }
    }
}

impl TickRecord {
    /// The QP status, or the controller mode when no QP ran ("solved", "primal_infeasible", "stopping")
    pub fn status_name(&self) -> &'static str {
        match self.qp_status {
            Some(s) => s.as_str(),
            None => self.mode.as_str(),
        }
    }
    /// The EE position error against its reference at knot 0, m (None without an EE reference)
    pub fn ee_error_m(&self) -> Option<f64> {
        self.ee_reference.map(|r| {
            let p = self.ee_position;
            ((p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2) + (p[2] - r[2]).powi(2)).sqrt()
        })
    }
}
