//! The data a run record holds: what the run is (`RunInfo`) and one `TickRecord` per control period (the
//! runtime's record, as the session made it). The reader rebuilds them from an MCAP file; the figures
//! use them.
use serde::{Deserialize, Serialize};
pub use wbmpc_runtime::metrics::StageSpan;
use wbmpc_runtime::TickRecord;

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

/// Everything a run record holds.
#[derive(Clone, Debug, Default)]
pub struct RunData {
    pub info: RunInfo,
    pub ticks: Vec<TickRecord>,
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
            let (status, mode) = (t.status_name(), t.mode.as_str());
            match out.iter_mut().find(|(s, m, _)| s == status && m == mode) {
                Some(e) => e.2 += 1,
                None => out.push((status.to_string(), mode.to_string(), 1)),
            }
        }
        out
    }

    /// W[task, knot] of one tick (None if the tick has no such entry).
    pub fn weight(&self, tick: &TickRecord, task: usize, knot: usize) -> Option<f64> {
        tick.weights.get(task * self.info.n_knots + knot).copied()
    }
}
