//! `metrics.json` of a run. Scripts and CI read these keys: keep them stable.
use crate::stats::Summary;
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct StageSpan {
    pub name: String,
    pub start_s: f64,
    pub end_s: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct MaxFinal {
    pub max: f64,
    pub r#final: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct MinMeanFinal {
    pub min: f64,
    pub mean: f64,
    pub r#final: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct SolveMs {
    pub median: f64,
    pub p95: f64,
    pub max: f64,
}

impl From<Summary> for SolveMs {
    fn from(s: Summary) -> Self {
        SolveMs {
            median: s.median,
            p95: s.p95,
            max: s.max,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct RunMetrics {
    pub behaviour: String,
    pub controller: String,
    pub sim: String,
    pub world: String,
    pub success: bool,
    /// why the run ended: "finished", "time_limit", "safe_stop", "sim_error: ..."
    pub end_reason: String,
    pub duration_s: f64,
    pub ticks: usize,
    pub stages: Vec<StageSpan>,
    pub solve_ms: SolveMs,
    pub solver_failures: usize,
    pub ee_position_error_m: MaxFinal,
    pub manipulability: MinMeanFinal,
    pub base_speed_max_mps: f64,
    pub collision_clearance_min_m: f64,
    pub joint_limit_violation_max: f64,
    /// ticks at which some arm joint's commanded velocity has a second difference
    /// |u[t+1] - 2 u[t] + u[t-1]| above 0.5 rad/s (`run::arm_command_chatter_ticks`): a few at stage
    /// switches, one per tick when the plan flips between two branches
    pub arm_command_chatter_ticks: usize,
    /// ticks at which some base control (a wheel speed of a diff-drive base; vx, vy, omega of an omni
    /// base) is commanded within 1 % of its limit (`run::base_limit_ticks`)
    pub base_limit_ticks: usize,
    pub realtime_factor: f64,
    pub plan_versions: Vec<String>,
    pub diagnostics: Vec<String>,
    /// door success criteria and timeline, in worlds with a door
    #[serde(skip_serializing_if = "Option::is_none")]
    pub door: Option<super::door::DoorMetrics>,
    /// what the run recorded: {"mcap": counts and path, "video": frames and path}
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<serde_json::Value>,
}
