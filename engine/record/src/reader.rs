//! Read a wbmpc MCAP recording back into `RunData` (with the mcap crate), plus what each channel holds.
//! Reads both recording formats (`schema::RECORDING_FORMAT`): 1, all JSON, and 2, with the Foxglove
//! channels in protobuf; a newer format is refused with a message that says so.
use crate::data::{RunData, RunInfo};
use crate::recorder::LOG_NAME_TICK;
use crate::schema;
use crate::RecordError;
use base64::Engine as _;
use foxglove::Decode;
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
    /// the recording's format (`schema::RECORDING_FORMAT`; 1 for files without one)
    pub format: u64,
    /// the URDF, transforms, world and plans (format 2; empty before)
    pub scene: crate::scene_figure::RecordedScene,
    /// why the file ends before its end (a run killed mid-write: the messages up to the last whole
    /// chunk are read), None for a whole file
    pub truncated: Option<String>,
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
    let mut has_info = false;
    let mut read = 0usize;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            // a file cut off mid-write (a run killed): keep what came before
            Err(e) if read > 0 => {
                rec.truncated = Some(format!(
                    "the recording is unreadable after {read} messages ({e}): cut off (a run \
                     killed while writing it) or damaged; what came before is read"
                ));
                break;
            }
            Err(e) => return Err(rerr(e.to_string())),
        };
        read += 1;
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
        let at = m.log_time as f64 * 1e-9;
        let bad = |what: &str| rerr(format!("message {} on {topic} {what}", m.sequence));
        if m.channel.message_encoding == "protobuf" {
            match topic {
                schema::DIAGNOSTICS => {
                    let log = foxglove::messages::Log::decode(&m.data[..])
                        .map_err(|e| bad(&format!("is not a foxglove.Log: {e}")))?;
                    let d = Diagnostic {
                        t: at,
                        level: Level::from_foxglove(log.level.clamp(0, 255) as u8),
                        message: log.message,
                    };
                    if log.name == LOG_NAME_TICK {
                        let k = (at / rec.data.info.tick_s.max(1e-9)).round() as u64;
                        ticks.entry(k).or_default().diagnostics.push(d.clone());
                    }
                    rec.diagnostics.push(d);
                }
                schema::MPC_PLAN => {
                    let plan = foxglove::messages::SceneUpdate::decode(&m.data[..])
                        .map_err(|e| bad(&format!("is not a foxglove.SceneUpdate: {e}")))?;
                    let (_, ee_reference, _, base_reference) = crate::scene::plan_paths(&plan);
                    let k = (at / rec.data.info.tick_s.max(1e-9)).round() as u64;
                    let t = ticks.entry(k).or_default();
                    t.ee_reference_path = ee_reference;
                    t.base_reference_path = base_reference;
                    rec.scene.plans.insert(m.log_time, plan);
                }
                schema::WORLD_SCENE => {
                    rec.scene.world = foxglove::messages::SceneUpdate::decode(&m.data[..])
                        .map_err(|e| bad(&format!("is not a foxglove.SceneUpdate: {e}")))?;
                }
                schema::TF | schema::TF_STATIC => {
                    let tf = foxglove::messages::FrameTransforms::decode(&m.data[..])
                        .map_err(|e| bad(&format!("is not a foxglove.FrameTransforms: {e}")))?;
                    if topic == schema::TF {
                        rec.scene.tf.insert(m.log_time, tf);
                    } else {
                        rec.scene.statics.extend(tf.transforms);
                    }
                }
                schema::CAMERA => {
                    let image = foxglove::messages::CompressedImage::decode(&m.data[..])
                        .map_err(|e| bad(&format!("is not a foxglove.CompressedImage: {e}")))?;
                    rec.images.push((at, image.data.to_vec()));
                }
                _ => {}
            }
            continue;
        }
        if m.channel.message_encoding == "cdr" && topic == schema::ROBOT_DESCRIPTION {
            rec.scene.urdf = schema::cdr_string_text(&m.data)
                .ok_or_else(|| bad("is not a std_msgs/msg/String"))?
                .to_string();
            continue;
        }
        if m.channel.message_encoding != "json" {
            continue;
        }
        let v: Value =
            serde_json::from_slice(&m.data).map_err(|e| bad(&format!("is not JSON: {e}")))?;
        let tick_of = |v: &Value| v["tick"].as_u64();
        match topic {
            schema::RUN_INFO => {
                let format = v["format"].as_u64().unwrap_or(1);
                if format > schema::RECORDING_FORMAT {
                    return Err(RecordError::NewerFormat {
                        path: path.to_path_buf(),
                        found: format,
                        supported: schema::RECORDING_FORMAT,
                    });
                }
                rec.format = format;
                rec.data.info = serde_json::from_value::<RunInfo>(v)
                    .map_err(|e| rerr(format!("{topic}: {e}")))?;
                has_info = true;
            }
            schema::RUN_SUMMARY => {
                if !v["metrics"].is_null() {
                    rec.data.metrics = Some(v["metrics"].clone());
                }
                rec.recorder = Some(v["recorder"].clone());
            }
            // format 1: camera frames and diagnostics in JSON
            schema::CAMERA => {
                let png = v["data"]
                    .as_str()
                    .and_then(|s| base64::engine::general_purpose::STANDARD.decode(s).ok())
                    .ok_or_else(|| bad("has no base64 data"))?;
                rec.images.push((at, png));
            }
            schema::DIAGNOSTICS => {
                let d = Diagnostic {
                    t: at,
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
    if rec.truncated.is_none() && read > 0 && !buf.ends_with(mcap::MAGIC) {
        rec.truncated = Some(format!(
            "the recording ends early (no footer) after {read} messages: a run killed while \
             writing it; what came before is read"
        ));
    }
    if !has_info {
        return Err(rerr(
            "not a wbmpc recording: it has no /run/info channel".into(),
        ));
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

#[cfg(test)]
mod tests {
    use super::*;

    /// An MCAP file with one JSON message per (topic, payload).
    fn write(path: &Path, messages: &[(&str, Value)]) {
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .create(file)
            .unwrap();
        for (i, (topic, v)) in messages.iter().enumerate() {
            let sid = w.add_schema("x", "jsonschema", b"{}").unwrap();
            let cid = w.add_channel(sid, topic, "json", &BTreeMap::new()).unwrap();
            let header = mcap::records::MessageHeader {
                channel_id: cid,
                sequence: i as u32,
                log_time: 0,
                publish_time: 0,
            };
            w.write_to_known_channel(&header, &serde_json::to_vec(v).unwrap())
                .unwrap();
        }
        w.finish().unwrap();
    }

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("wbmpc-reader-{}-{name}.mcap", std::process::id()))
    }

    #[test]
    fn a_newer_format_is_refused_with_a_message_that_says_so() {
        let path = tmp("newer");
        let info = serde_json::json!({"robot": "r", "format": schema::RECORDING_FORMAT + 1});
        let ticks = serde_json::json!({"tick": 0, "t": 0.0, "position": [0.0]});
        write(
            &path,
            &[(schema::RUN_INFO, info), (schema::JOINT_STATES, ticks)],
        );
        let e = read_mcap(&path).unwrap_err().to_string();
        assert!(
            e.contains("is of format 3, newer than this wbmpc reads (formats 1 to 2)")
                && e.contains(&path.display().to_string()),
            "{e}"
        );
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn an_mcap_file_of_another_program_is_not_a_wbmpc_recording() {
        let path = tmp("other");
        write(&path, &[("/camera/points", serde_json::json!({"x": 1}))]);
        let e = read_mcap(&path).unwrap_err().to_string();
        assert!(
            e.contains("not a wbmpc recording: it has no /run/info channel"),
            "{e}"
        );
        let _ = std::fs::remove_file(path);
    }
}
