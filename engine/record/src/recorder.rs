//! The MCAP recorder: a logging thread fed by a bounded channel. The control loop only ever calls
//! `try_send`; when the channel is full the tick is dropped and counted, never waited for. Frames for `/tf`
//! (forward kinematics of every link) and the predicted EE path are computed here, on the logging thread.
use crate::data::RunInfo;
use crate::schema;
use crate::RecordError;
use base64::Engine as _;
use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use nalgebra::{Isometry3, Point3};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use wbmpc_core::model::{world_from_base, KinematicsData, RobotModel};
use wbmpc_runtime::TickRecord;

/// The logging thread closes its chunk and flushes the file this often (wall time).
const FLUSH_EVERY: std::time::Duration = std::time::Duration::from_millis(500);

/// How the recorder runs.
#[derive(Debug)]
pub struct RecorderOptions {
    /// messages the channel holds before ticks are dropped (default 1024: 10 s at 100 Hz)
    pub capacity: usize,
    /// testing hook: the logging thread waits for one message on this before it reads anything, so a test
    /// can force a consumer that is slower than the producer
    pub hold_consumer: Option<Receiver<()>>,
    /// testing hook: the logging thread sleeps this long after every message (a slow disk, a busy core)
    pub consumer_delay: Option<std::time::Duration>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            capacity: 1024,
            hold_consumer: None,
            consumer_delay: None,
        }
    }
}

/// What a finished recording holds.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RecordStats {
    pub path: PathBuf,
    /// ticks the control loop handed to the recorder
    pub ticks_offered: u64,
    /// ticks written (offered minus dropped)
    pub ticks_recorded: u64,
    /// ticks dropped because the channel was full (the control loop never waits for the recorder)
    pub ticks_dropped: u64,
    pub diagnostics_dropped: u64,
    /// MCAP messages written on all channels
    pub messages_written: u64,
    pub bytes: u64,
}

enum Msg {
    Tick(Box<TickRecord>),
    /// a PNG camera frame at sim time t
    Image {
        t: f64,
        png: Vec<u8>,
    },
    Diagnostic {
        t: f64,
        level: u8,
        message: String,
    },
    Finish(Box<Value>),
}

/// Records a run into an MCAP file. Create it before the loop, call [`Recorder::record`] once per tick, and
/// [`Recorder::finish`] after it (dropping it finishes the file too, without a summary).
pub struct Recorder {
    tx: Option<SyncSender<Msg>>,
    recycled: Receiver<Box<TickRecord>>,
    /// a tick buffer kept from a refused send
    spare: Option<Box<TickRecord>>,
    path: PathBuf,
    offered: u64,
    dropped: u64,
    diagnostics_dropped: u64,
    images_dropped: Arc<AtomicU64>,
    handle: Option<JoinHandle<Result<(u64, u64), RecordError>>>,
}

/// Hands camera frames (PNG) to the recorder from another thread (the video encoder); never waits.
#[derive(Clone)]
pub struct ImageSink {
    tx: SyncSender<Msg>,
    dropped: Arc<AtomicU64>,
}

impl ImageSink {
    /// Record a PNG frame taken at sim time `t` on `/camera/chase`; false if it was dropped.
    pub fn send(&self, t: f64, png: Vec<u8>) -> bool {
        let ok = self.tx.try_send(Msg::Image { t, png }).is_ok();
        if !ok {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        ok
    }
}

impl Recorder {
    /// Open `path` (its folder must exist), write the header and the channels, start the logging thread.
    pub fn create(
        path: &Path,
        model: Arc<RobotModel>,
        info: RunInfo,
        options: RecorderOptions,
    ) -> Result<Recorder, RecordError> {
        let werr = |m: String| RecordError::Write {
            path: path.to_path_buf(),
            message: m,
        };
        let file = File::create(path).map_err(|e| werr(e.to_string()))?;
        let mut writer = WriteOptions::new()
            .compression(None)
            .library(format!("wbmpc {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| werr(e.to_string()))?;
        let mut ids = BTreeMap::new();
        for (topic, name, schema) in schema::channels() {
            let data = serde_json::to_vec(&schema).map_err(|e| werr(e.to_string()))?;
            let sid = writer
                .add_schema(name, "jsonschema", &data)
                .map_err(|e| werr(e.to_string()))?;
            let cid = writer
                .add_channel(sid, topic, "json", &BTreeMap::new())
                .map_err(|e| werr(e.to_string()))?;
            ids.insert(topic, cid);
        }
        let (tx, rx) = mpsc::sync_channel(options.capacity.max(1));
        // written ticks come back for reuse, so a steady recording allocates nothing on the loop's side
        let (recycle_tx, recycle_rx) = mpsc::sync_channel(options.capacity.max(1) + 1);
        let mut logger = Logger {
            writer,
            recycle: recycle_tx,
            delay: None,
            plan_version: String::new(),
            ids,
            sequence: 0,
            written: 0,
            kin: KinematicsData::new(&model),
            links: LinkTree::new(&model),
            model,
            info,
            path: path.to_path_buf(),
        };
        let hold = options.hold_consumer;
        logger.delay = options.consumer_delay;
        let handle = std::thread::Builder::new()
            .name("wbmpc-recorder".into())
            .spawn(move || {
                if let Some(h) = hold {
                    let _ = h.recv();
                }
                logger.run(rx)
            })
            .map_err(|e| RecordError::Thread(e.to_string()))?;
        Ok(Recorder {
            tx: Some(tx),
            recycled: recycle_rx,
            spare: None,
            path: path.to_path_buf(),
            offered: 0,
            dropped: 0,
            diagnostics_dropped: 0,
            images_dropped: Arc::default(),
            handle: Some(handle),
        })
    }

    /// Hand one tick to the logging thread without waiting; false if it was dropped (channel full or the
    /// thread gone).
    pub fn record(&mut self, tick: TickRecord) -> bool {
        self.record_with(|t| *t = tick)
    }

    /// Like `record`, but `fill` writes into a tick buffer the logging thread has finished with (use
    /// `clone_from` to keep its capacity): once the buffers have grown, recording allocates nothing here.
    pub fn record_with(&mut self, fill: impl FnOnce(&mut TickRecord)) -> bool {
        self.offered += 1;
        let mut buf = self
            .spare
            .take()
            .or_else(|| self.recycled.try_recv().ok())
            .unwrap_or_default();
        fill(&mut buf);
        let sent = match self.tx.as_ref() {
            Some(tx) => match tx.try_send(Msg::Tick(buf)) {
                Ok(()) => true,
                Err(
                    TrySendError::Full(Msg::Tick(b)) | TrySendError::Disconnected(Msg::Tick(b)),
                ) => {
                    self.spare = Some(b);
                    false
                }
                Err(_) => false,
            },
            None => false,
        };
        if !sent {
            self.dropped += 1;
        }
        sent
    }

    /// A diagnostic that belongs to no tick (foxglove.Log level: schema::LOG_INFO, LOG_WARNING, LOG_ERROR).
    pub fn diagnostic(&mut self, t: f64, level: u8, message: impl Into<String>) -> bool {
        let ok = self.try_send(Msg::Diagnostic {
            t,
            level,
            message: message.into(),
        });
        if !ok {
            self.diagnostics_dropped += 1;
        }
        ok
    }

    fn try_send(&mut self, m: Msg) -> bool {
        match self.tx.as_ref().map(|tx| tx.try_send(m)) {
            Some(Ok(())) => true,
            Some(Err(TrySendError::Full(_) | TrySendError::Disconnected(_))) | None => false,
        }
    }

    /// A handle for camera frames (None once finished).
    pub fn image_sink(&self) -> Option<ImageSink> {
        self.tx.as_ref().map(|tx| ImageSink {
            tx: tx.clone(),
            dropped: self.images_dropped.clone(),
        })
    }

    pub fn ticks_dropped(&self) -> u64 {
        self.dropped
    }
    pub fn ticks_offered(&self) -> u64 {
        self.offered
    }
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Write the summary (the run's metrics and the recorder's counts), close the file, join the thread.
    /// This one call waits: the loop is over.
    pub fn finish(mut self, metrics: Option<Value>) -> Result<RecordStats, RecordError> {
        self.close(metrics)
    }

    fn close(&mut self, metrics: Option<Value>) -> Result<RecordStats, RecordError> {
        let summary = json!({
            "metrics": metrics.unwrap_or(Value::Null),
            "recorder": {
                "ticks_offered": self.offered,
                "ticks_recorded": self.offered - self.dropped,
                "ticks_dropped": self.dropped,
                "diagnostics_dropped": self.diagnostics_dropped,
                "images_dropped": self.images_dropped.load(Ordering::Relaxed),
            }
        });
        if let Some(tx) = self.tx.take() {
            // blocking send: after the loop, waiting for the logger is what we want
            let _ = tx.send(Msg::Finish(Box::new(summary)));
        }
        let handle = self
            .handle
            .take()
            .ok_or_else(|| RecordError::Thread("recorder already finished".into()))?;
        let (written, bytes) = handle
            .join()
            .map_err(|_| RecordError::Thread("recorder thread panicked".into()))??;
        Ok(RecordStats {
            path: self.path.clone(),
            ticks_offered: self.offered,
            ticks_recorded: self.offered - self.dropped,
            ticks_dropped: self.dropped,
            diagnostics_dropped: self.diagnostics_dropped,
            messages_written: written,
            bytes,
        })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.handle.is_some() {
            if let Err(e) = self.close(None) {
                tracing::warn!("recording {}: {e}", self.path.display());
            }
        }
    }
}

/// Parent of every link and the names, resolved once.
struct LinkTree {
    names: Vec<String>,
    parent: Vec<Option<usize>>,
}

impl LinkTree {
    fn new(model: &RobotModel) -> Self {
        let tree = model.tree();
        LinkTree {
            names: tree.links.iter().map(|l| l.name.clone()).collect(),
            parent: tree
                .links
                .iter()
                .map(|l| l.parent_joint.map(|j| tree.joints[j].parent_link))
                .collect(),
        }
    }
}

struct Logger {
    writer: Writer<BufWriter<File>>,
    recycle: SyncSender<Box<TickRecord>>,
    delay: Option<std::time::Duration>,
    plan_version: String,
    ids: BTreeMap<&'static str, u16>,
    sequence: u32,
    written: u64,
    kin: KinematicsData,
    links: LinkTree,
    model: Arc<RobotModel>,
    info: RunInfo,
    path: PathBuf,
}

fn stamp(t: f64) -> Value {
    let t = t.max(0.0);
    let sec = t.floor();
    let nsec = ((t - sec) * 1e9).round().min(999_999_999.0);
    json!({"sec": sec as u64, "nsec": nsec as u64})
}

fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

/// Rounded to 1e-6 (um, urad): enough to look at, and half the bytes of a full-precision number.
fn r6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn v3(p: &[f64; 3]) -> Value {
    json!({"x": p[0], "y": p[1], "z": p[2]})
}

fn transform(t: &Value, parent: &str, child: &str, iso: &Isometry3<f64>) -> Value {
    let p = iso.translation.vector;
    let q = iso.rotation.coords; // [x, y, z, w]
    json!({
        "timestamp": t,
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": {"x": r6(p.x), "y": r6(p.y), "z": r6(p.z)},
        "rotation": {"x": r6(q[0]), "y": r6(q[1]), "z": r6(q[2]), "w": r6(q[3])},
    })
}

impl Logger {
    fn run(&mut self, rx: Receiver<Msg>) -> Result<(u64, u64), RecordError> {
        let mut first_error: Option<String> = None;
        let info = serde_json::to_value(&self.info).unwrap_or(Value::Null);
        if let Err(e) = self.put(schema::RUN_INFO, 0.0, &info) {
            first_error = Some(e);
        }
        let started = format!(
            "recording {} on {} ({} sim, world '{}')",
            self.info.behaviour, self.info.robot, self.info.sim, self.info.world
        );
        if let Err(e) = self.log(0.0, None, schema::LOG_INFO, &started) {
            first_error.get_or_insert(e);
        }
        let mut last_t = 0.0;
        let mut flushed = std::time::Instant::now();
        for msg in rx.iter() {
            if let Some(d) = self.delay {
                std::thread::sleep(d);
            }
            let r = match msg {
                Msg::Tick(tick) => {
                    last_t = tick.t;
                    let r = self.tick(&tick);
                    let _ = self.recycle.try_send(tick);
                    r
                }
                Msg::Diagnostic { t, level, message } => self.log(t, None, level, &message),
                Msg::Image { t, png } => {
                    let v = json!({
                        "timestamp": stamp(t),
                        "frame_id": "chase_camera",
                        "format": "png",
                        "data": base64::engine::general_purpose::STANDARD.encode(&png),
                    });
                    self.put(schema::CAMERA, t, &v)
                }
                Msg::Finish(summary) => {
                    let end = match summary["metrics"]["end_reason"].as_str() {
                        Some(why) => format!("run ended at t = {last_t:.2} s: {why}"),
                        None => format!("recording closed at t = {last_t:.2} s"),
                    };
                    let dropped = summary["recorder"]["ticks_dropped"].as_u64().unwrap_or(0);
                    let level = if dropped > 0 {
                        schema::LOG_WARNING
                    } else {
                        schema::LOG_INFO
                    };
                    let end = if dropped > 0 {
                        format!("{end}; the recorder dropped {dropped} ticks")
                    } else {
                        end
                    };
                    if let Err(e) = self.log(last_t, None, level, &end) {
                        first_error.get_or_insert(e);
                    }
                    let r = self.put(schema::RUN_SUMMARY, last_t, &summary);
                    if let (Err(e), None) = (r, &first_error) {
                        first_error = Some(e);
                    }
                    break;
                }
            };
            if let (Err(e), None) = (r, &first_error) {
                tracing::warn!("recording {}: {e}", self.path.display());
                first_error = Some(e);
            }
            // a closed chunk on disk at least every FLUSH_EVERY: a process killed before `finish`
            // (a second Ctrl-C) leaves a file whose chunks a streaming reader still reads
            if flushed.elapsed() >= FLUSH_EVERY {
                flushed = std::time::Instant::now();
                if let (Err(e), None) = (self.writer.flush(), &first_error) {
                    first_error = Some(e.to_string());
                }
            }
        }
        let finish = self.writer.finish().map_err(|e| e.to_string());
        if let (Err(e), None) = (finish, &first_error) {
            first_error = Some(e);
        }
        if let Some(message) = first_error {
            return Err(RecordError::Write {
                path: self.path.clone(),
                message,
            });
        }
        let bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        Ok((self.written, bytes))
    }

    fn put(&mut self, topic: &'static str, t: f64, v: &Value) -> Result<(), String> {
        let data = serde_json::to_vec(v).map_err(|e| e.to_string())?;
        let channel_id = self.ids[topic];
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: self.sequence,
                    log_time: nanos(t),
                    publish_time: nanos(t),
                },
                &data,
            )
            .map_err(|e| e.to_string())?;
        self.written += 1;
        Ok(())
    }

    fn log(&mut self, t: f64, tick: Option<u64>, level: u8, message: &str) -> Result<(), String> {
        let mut v = json!({
            "timestamp": stamp(t),
            "level": level,
            "message": message,
            "name": "wbmpc",
            "file": "",
            "line": 0,
        });
        if let Some(k) = tick {
            v["tick"] = json!(k);
        }
        self.put(schema::DIAGNOSTICS, t, &v)
    }

    fn tick(&mut self, s: &TickRecord) -> Result<(), String> {
        let ts = stamp(s.t);
        let k = (s.t / self.info.tick_s.max(1e-9)).round() as u64;
        let nx = self.info.state_names.len();
        let (wj_names, wj_pos): (Vec<&str>, Vec<f64>) =
            s.world_joints.iter().map(|(n, a)| (n.as_str(), *a)).unzip();
        let joint_states = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "name": self.info.state_names, "position": s.x,
            "command_name": self.info.control_names, "command": s.u,
            "world_joint_name": wj_names, "world_joint_position": wj_pos,
        });
        self.put(schema::JOINT_STATES, s.t, &joint_states)?;

        let mut tracking = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "ee_position": v3(&s.ee_position),
            "manipulability": s.manipulability,
            "base_speed_mps": s.base_speed_mps,
            "clearance_m": s.clearance_m,
        });
        if let Some(r) = &s.ee_reference {
            tracking["ee_reference"] = v3(r);
        }
        if let Some(b) = &s.base_reference {
            tracking["base_reference"] = json!({"x": b[0], "y": b[1]});
        }
        self.put(schema::TRACKING, s.t, &tracking)?;

        let tf = self.frames(s, &ts);
        self.put(schema::TF, s.t, &tf)?;

        let predicted: Vec<Vec<f64>> = if nx > 0 {
            s.predicted_x
                .chunks_exact(nx)
                .map(|x| x.iter().map(|v| r6(*v)).collect())
                .collect()
        } else {
            Vec::new()
        };
        let predicted_ee: Vec<[f64; 3]> = predicted
            .iter()
            .filter(|x| x.len() == self.model.nx())
            .map(|x| {
                self.model.forward_kinematics(&x[3..], &mut self.kin);
                let p = world_from_base(x[0], x[1], x[2])
                    * self.kin.base_from_link[self.model.ee_frame().0]
                    * self.model.link_from_ee()
                    * Point3::origin();
                [r6(p.x), r6(p.y), r6(p.z)]
            })
            .collect();
        let solution = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "status": s.status_name(), "mode": s.mode.as_str(),
            "qp_iterations": s.qp_iterations, "solve_ms": s.solve_ms, "lm_damping": s.lm_damping,
            "prepare_ms": s.prepare_ms, "feedback_ms": s.feedback_ms, "qp_ms": s.qp_ms,
            "knot_dt_s": self.info.knot_dt_s,
            "predicted_x": predicted, "predicted_ee": predicted_ee,
        });
        self.put(schema::MPC_SOLUTION, s.t, &solution)?;

        let nk = self.info.n_knots.max(1);
        let rows: Vec<&[f64]> = s.weights.chunks(nk).collect();
        let w0: Vec<f64> = rows.iter().map(|r| r[0]).collect();
        let weights = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "tasks": self.info.task_names, "n_knots": self.info.n_knots,
            "w": rows, "w0": w0,
        });
        self.put(schema::MPC_WEIGHTS, s.t, &weights)?;

        let costs = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "tasks": self.info.task_names, "cost": s.task_costs,
        });
        self.put(schema::MPC_TASK_COSTS, s.t, &costs)?;

        let stage = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "stage": s.stage, "plan_version": s.plan_version,
        });
        self.put(schema::STAGE, s.t, &stage)?;

        if s.plan_version != self.plan_version {
            if !self.plan_version.is_empty() {
                let msg = format!("t = {:.2} s: plan {} takes over", s.t, s.plan_version);
                self.log(s.t, Some(k), schema::LOG_INFO, &msg)?;
            }
            self.plan_version.clone_from(&s.plan_version);
        }
        for d in &s.diagnostics {
            self.log(d.t, Some(k), d.level.foxglove(), &d.message)?;
        }
        Ok(())
    }

    /// world -> root link (the base), every link from its parent link, the EE frame and its reference.
    fn frames(&mut self, s: &TickRecord, ts: &Value) -> Value {
        let mut out = Vec::with_capacity(self.links.names.len() + 3);
        if s.x.len() == self.model.nx() {
            self.model.forward_kinematics(&s.x[3..], &mut self.kin);
            let world_from_root = world_from_base(s.x[0], s.x[1], s.x[2]);
            out.push(transform(
                ts,
                "world",
                &self.links.names[0],
                &world_from_root,
            ));
            for (li, parent) in self.links.parent.iter().enumerate() {
                if let Some(p) = *parent {
                    let parent_from_child =
                        self.kin.base_from_link[p].inverse() * self.kin.base_from_link[li];
                    out.push(transform(
                        ts,
                        &self.links.names[p],
                        &self.links.names[li],
                        &parent_from_child,
                    ));
                }
            }
            let ee_link = &self.links.names[self.model.ee_frame().0];
            out.push(transform(ts, ee_link, "ee", self.model.link_from_ee()));
        }
        if let Some(r) = &s.ee_reference {
            let iso = Isometry3::translation(r[0], r[1], r[2]);
            out.push(transform(ts, "world", "ee_reference", &iso));
        }
        json!({ "transforms": out })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_split_seconds_and_nanoseconds() {
        assert_eq!(stamp(1.25), json!({"sec": 1, "nsec": 250_000_000}));
        assert_eq!(stamp(-1.0), json!({"sec": 0, "nsec": 0}));
        assert_eq!(nanos(2.5), 2_500_000_000);
    }
}
