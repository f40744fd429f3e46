//! Read a wbmpc MCAP recording back into `RunData` (with the mcap crate), plus what each channel holds.
use crate::data::{RunData, RunInfo};
use crate::schema;
use crate::RecordError;
use base64::Engine as _;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use wbmpc_runtime::{Diagnostic, Level, TickRecord};

/// One channel of a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelSummary {
    pub topic: String,
    pub schema: String,
    pub messages: u64,
}

/// A recording read back.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    pub data: RunData,
    pub channels: Vec<ChannelSummary>,
    pub diagnostics: Vec<Diagnostic>,
    /// the recorder's own counts from `/run/summary` (ticks offered, recorded, dropped)
    pub recorder: Option<Value>,
    /// camera frames from `/camera/chase`: (sim time, PNG bytes)
    pub images: Vec<(f64, Vec<u8>)>,
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().map(num).collect())
        .unwrap_or_default()
}

fn strs(v: &Value) -> Vec<String> {
    v.as_array()
        .map(|a| {
            a.iter()
                .map(|s| s.as_str().unwrap_or_default().to_string())
                .collect()
        })
        .unwrap_or_default()
}

fn xyz(v: &Value) -> Option<[f64; 3]> {
    v.as_object()
        .map(|_| [num(&v["x"]), num(&v["y"]), num(&v["z"])])
}

/// Read `path`. Messages on unknown topics are counted but otherwise ignored.
pub fn read_mcap(path: &Path) -> Result<Recording, RecordError> {
    let rerr = |m: String| RecordError::Read {
        path: path.to_path_buf(),
        message: m,
    };
    let buf = std::fs::read(path).map_err(|e| rerr(e.to_string()))?;
    let stream = mcap::MessageStream::new(&buf).map_err(|e| rerr(e.to_string()))?;
    let mut channels: Vec<ChannelSummary> = Vec::new();
    let mut ticks: BTreeMap<u64, TickRecord> = BTreeMap::new();
    let mut rec = Recording::default();
    for m in stream {
        let m = m.map_err(|e| rerr(e.to_string()))?;
        let topic = m.channel.topic.as_str();
        let schema_name = m
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        match channels.iter_mut().find(|c| c.topic == topic) {
            Some(c) => c.messages += 1,
            None => channels.push(ChannelSummary {
                topic: topic.to_string(),
                schema: schema_name,
                messages: 1,
            }),
        }
        if m.channel.message_encoding != "json" {
            continue;
        }
        let v: Value = serde_json::from_slice(&m.data).map_err(|e| {
            rerr(format!(
                "message {} on {topic} is not JSON: {e}",
                m.sequence
            ))
        })?;
        let tick_of = |v: &Value| v["tick"].as_u64();
        match topic {
            schema::RUN_INFO => {
                rec.data.info = serde_json::from_value::<RunInfo>(v)
                    .map_err(|e| rerr(format!("{topic}: {e}")))?;
            }
            schema::RUN_SUMMARY => {
                if !v["metrics"].is_null() {
                    rec.data.metrics = Some(v["metrics"].clone());
                }
                rec.recorder = Some(v["recorder"].clone());
            }
            schema::CAMERA => {
                let png = v["data"]
                    .as_str()
                    .and_then(|s| base64::engine::general_purpose::STANDARD.decode(s).ok())
                    .ok_or_else(|| {
                        rerr(format!(
                            "message {} on {topic} has no base64 data",
                            m.sequence
                        ))
                    })?;
                rec.images.push((m.log_time as f64 * 1e-9, png));
            }
            schema::DIAGNOSTICS => {
                let d = Diagnostic {
                    t: m.log_time as f64 * 1e-9,
                    level: Level::from_foxglove(v["level"].as_u64().unwrap_or(2).min(255) as u8),
                    message: v["message"].as_str().unwrap_or_default().to_string(),
                };
                if let Some(k) = tick_of(&v) {
                    ticks.entry(k).or_default().diagnostics.push(d.clone());
                }
                rec.diagnostics.push(d);
            }
            _ => {
                let Some(k) = tick_of(&v) else { continue };
                let t = ticks.entry(k).or_default();
                t.t = num(&v["t"]);
                match topic {
                    schema::JOINT_STATES => {
                        t.x = nums(&v["position"]);
                        t.u = nums(&v["command"]);
                        t.world_joints = strs(&v["world_joint_name"])
                            .into_iter()
                            .zip(nums(&v["world_joint_position"]))
                            .collect();
                    }
                    schema::TRACKING => {
                        t.ee_position = xyz(&v["ee_position"]).unwrap_or([f64::NAN; 3]);
                        t.ee_reference = xyz(&v["ee_reference"]);
                        t.base_reference = v["base_reference"].as_object().map(|_| {
                            [
                                num(&v["base_reference"]["x"]),
                                num(&v["base_reference"]["y"]),
                            ]
                        });
                        t.manipulability = num(&v["manipulability"]);
                        t.base_speed_mps = num(&v["base_speed_mps"]);
                        // null is how a recording says "no obstacles" (+inf)
                        t.clearance_m = v["clearance_m"].as_f64().unwrap_or(f64::INFINITY);
                    }
                    schema::MPC_SOLUTION => {
                        t.qp_status = v["status"]
                            .as_str()
                            .and_then(wbmpc_core::qp::QpStatus::parse);
                        t.mode = v["mode"]
                            .as_str()
                            .and_then(|m| serde_json::from_value(Value::from(m)).ok())
                            .unwrap_or(t.mode);
                        t.qp_iterations = v["qp_iterations"].as_u64().unwrap_or(0) as usize;
                        t.solve_ms = num(&v["solve_ms"]);
                        // recordings before the runtime's split timings have none
                        t.prepare_ms = v["prepare_ms"].as_f64().unwrap_or(f64::NAN);
                        t.feedback_ms = v["feedback_ms"].as_f64().unwrap_or(f64::NAN);
                        t.qp_ms = v["qp_ms"].as_f64().unwrap_or(f64::NAN);
                        // recordings before the adaptive damping have none
                        t.lm_damping = v["lm_damping"].as_f64().unwrap_or(f64::NAN);
                        t.predicted_x = v["predicted_x"]
                            .as_array()
                            .map(|a| a.iter().flat_map(nums).collect())
                            .unwrap_or_default();
                    }
                    schema::MPC_WEIGHTS => {
                        t.weights = v["w"]
                            .as_array()
                            .map(|a| a.iter().flat_map(nums).collect())
                            .unwrap_or_default();
                    }
                    schema::MPC_TASK_COSTS => t.task_costs = nums(&v["cost"]),
                    schema::STAGE => {
                        t.stage = v["stage"].as_str().unwrap_or_default().to_string();
                        t.plan_version = v["plan_version"].as_str().unwrap_or_default().to_string();
                    }
                    _ => {}
                }
            }
        }
    }
    rec.channels = channels;
    // a tick counts if its joint states were recorded (a tick is written whole or dropped whole)
    rec.data.ticks = ticks.into_values().filter(|t| !t.x.is_empty()).collect();
    if rec.data.ticks.is_empty() {
        return Err(RecordError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(rec)
}
