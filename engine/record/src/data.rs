//! The data a run record holds: what the run is (`RunInfo`) and one `Tick` per control period. The CLI
//! fills these from its control loop; the reader rebuilds them from an MCAP file; the figures use them.
use serde::{Deserialize, Serialize};

/// What the run is. Names are resolved once here, never per tick.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub robot: String,
    pub behaviour: String,
    pub sim: String,
    pub world: String,
    /// control period, s
    pub tick_s: f64,
    /// spacing of the horizon's knots, s
    pub knot_dt_s: f64,
    /// N + 1
    pub n_knots: usize,
    pub state_names: Vec<String>,
    pub control_names: Vec<String>,
    pub task_names: Vec<String>,
}

/// One control tick as recorded.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tick {
    /// simulation time, s
    pub t: f64,
    /// measured whole-body state (x, y, theta, q...)
    pub x: Vec<f64>,
    /// control sent this tick
    pub u: Vec<f64>,
    /// world_from_ee translation, m
    pub ee_position: [f64; 3],
    pub ee_reference: Option<[f64; 3]>,
    pub manipulability: f64,
    pub base_speed_mps: f64,
    /// +inf without obstacles
    pub clearance_m: f64,
    pub solve_ms: f64,
    pub qp_iterations: usize,
    /// the MPC's Levenberg-Marquardt term for the next tick (adaptive; 0 without one)
    pub lm_damping: f64,
    /// QP status (lower case)
    pub status: String,
    /// controller mode (tracking, holding, stopping, stopped)
    pub mode: String,
    pub stage: String,
    pub plan_version: String,
    pub world_joints: Vec<(String, f64)>,
    /// W[i, k], row-major by task (n_tasks x n_knots)
    pub weights: Vec<f64>,
    pub task_costs: Vec<f64>,
    /// predicted x_0..x_N flattened (empty if the controller has none)
    pub predicted_x: Vec<f64>,
    /// diagnostics raised in this tick
    pub diagnostics: Vec<String>,
    /// base (x, y) reference at knot 0, when a base-position task is weighted
    pub base_reference: Option<[f64; 2]>,
}

/// A stage of the run, from its first tick to the first tick of the next stage (or the end).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageSpan {
    pub name: String,
    pub start_s: f64,
    pub end_s: f64,
}

/// Everything a run record holds.
#[derive(Clone, Debug, Default)]
pub struct RunData {
    pub info: RunInfo,
    pub ticks: Vec<Tick>,
    /// metrics of the run (metrics.json), when known
    pub metrics: Option<serde_json::Value>,
}

impl RunData {
    /// The stage timeline from the ticks' stage names (consecutive ticks with one name form a span).
    pub fn stages(&self) -> Vec<StageSpan> {
        let mut out: Vec<StageSpan> = Vec::new();
        for (i, t) in self.ticks.iter().enumerate() {
            let end = self
                .ticks
                .get(i + 1)
                .map_or(t.t + self.info.tick_s.max(0.0), |n| n.t);
            match out.last_mut() {
                Some(last) if last.name == t.stage => last.end_s = end,
                _ => out.push(StageSpan {
                    name: t.stage.clone(),
                    start_s: t.t,
                    end_s: end,
                }),
            }
        }
        out
    }

    /// How many ticks had each (QP status, controller mode), in order of first appearance.
    pub fn status_counts(&self) -> Vec<(String, String, usize)> {
        let mut out: Vec<(String, String, usize)> = Vec::new();
        for t in &self.ticks {
            match out
                .iter_mut()
                .find(|(s, m, _)| *s == t.status && *m == t.mode)
            {
                Some(e) => e.2 += 1,
                None => out.push((t.status.clone(), t.mode.clone(), 1)),
            }
        }
        out
    }

    /// W[task, knot] of one tick (None if the tick has no such entry).
    pub fn weight(&self, tick: &Tick, task: usize, knot: usize) -> Option<f64> {
        tick.weights.get(task * self.info.n_knots + knot).copied()
    }
}
