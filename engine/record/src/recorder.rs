//! The recorder: a logging thread fed by a bounded channel, writing an MCAP file and/or serving the
//! live view (`live`). The control loop only ever calls `try_send`; when the channel is full the tick is
//! dropped and counted, never waited for. Everything else happens on the logging thread: the frames
//! for `/tf` (forward kinematics of every link), the predicted EE path and the plan's scene, the
//! JSON and protobuf encoding.
use crate::convert::{nanos, timestamp};
use crate::data::RunInfo;
use crate::frames::Frames;
use crate::live::LiveServer;
use crate::robot_description::robot_description;
use crate::scene::{plan_scene, world_scene};
use crate::schema;
use crate::RecordError;
use foxglove::messages::{CompressedImage, Log};
use foxglove::Encode;
use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use wbmpc_core::model::RobotModel;
use wbmpc_core::world::World;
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
    /// serve the channels live over the Foxglove WebSocket protocol on 127.0.0.1 at this port (0: any
    /// free port) as well (default: none)
    pub live: Option<u16>,
    /// folders where the URDF's mesh files are looked for after the URDF's own (default: none)
    pub mesh_search: Vec<PathBuf>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            capacity: 1024,
            hold_consumer: None,
            consumer_delay: None,
            live: None,
            mesh_search: Vec::new(),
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

/// Records a run into an MCAP file and/or serves it live. Create it before the loop, call
/// [`Recorder::record`] once per tick, and [`Recorder::finish`] after it (dropping it finishes the file
/// too, without a summary).
pub struct Recorder {
    tx: Option<SyncSender<Msg>>,
    live_port: Option<u16>,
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
    /// Open `path` (its folder must exist; None: no file) and write the header and the channels, start
    /// the live server when `options.live` asks for one, start the logging thread. `world` is the world
    /// of the run (its solids go into the scene).
    pub fn create(
        path: Option<&Path>,
        model: Arc<RobotModel>,
        world: &World,
        info: RunInfo,
        options: RecorderOptions,
    ) -> Result<Recorder, RecordError> {
        let shown = path.map_or_else(|| PathBuf::from("(live only)"), Path::to_path_buf);
        let werr = |m: String| RecordError::Write {
            path: shown.clone(),
            message: m,
        };
        let channels = schema::channels();
        let mut writer = None;
        let mut ids = BTreeMap::new();
        if let Some(path) = path {
            let file = File::create(path).map_err(|e| werr(e.to_string()))?;
            let mut w = WriteOptions::new()
                .compression(None)
                .library(format!("wbmpc {}", env!("CARGO_PKG_VERSION")))
                .create(BufWriter::new(file))
                .map_err(|e| werr(e.to_string()))?;
            for c in &channels {
                let sid = w
                    .add_schema(&c.schema_name, &c.schema_encoding, &c.schema_data)
                    .map_err(|e| werr(e.to_string()))?;
                let cid = w
                    .add_channel(sid, c.topic, &c.message_encoding, &BTreeMap::new())
                    .map_err(|e| werr(e.to_string()))?;
                ids.insert(c.topic, cid);
            }
            writer = Some(w);
        }
        let live = match options.live {
            Some(port) => Some(LiveServer::start(
                port,
                &channels,
                &format!("wbmpc: {} on {}", info.behaviour, info.robot),
            )?),
            None => None,
        };
        let live_port = live.as_ref().map(LiveServer::port);
        let description =
            robot_description(model.urdf_path(), &options.mesh_search).map_err(|e| {
                werr(format!(
                    "cannot read the URDF {}: {e}",
                    model.urdf_path().display()
                ))
            })?;
        let (tx, rx) = mpsc::sync_channel(options.capacity.max(1));
        // written ticks come back for reuse, so a steady recording allocates nothing on the loop's side
        let (recycle_tx, recycle_rx) = mpsc::sync_channel(options.capacity.max(1) + 1);
        let mut logger = Logger {
            writer,
            live,
            recycle: recycle_tx,
            delay: options.consumer_delay,
            plan_version: String::new(),
            ids,
            sequence: 0,
            written: 0,
            buf: Vec::with_capacity(64 * 1024),
            frames: Frames::new(model.clone(), world),
            description,
            scene: world_scene(world),
            model,
            info,
            path: path.map(Path::to_path_buf),
        };
        let hold = options.hold_consumer;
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
            live_port,
            recycled: recycle_rx,
            spare: None,
            path: shown,
            offered: 0,
            dropped: 0,
            diagnostics_dropped: 0,
            images_dropped: Arc::default(),
            handle: Some(handle),
        })
    }

    /// The port of the live view (None without `RecorderOptions::live`).
    pub fn live_port(&self) -> Option<u16> {
        self.live_port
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

struct Logger {
    writer: Option<Writer<BufWriter<File>>>,
    live: Option<LiveServer>,
    recycle: SyncSender<Box<TickRecord>>,
    delay: Option<std::time::Duration>,
    plan_version: String,
    ids: BTreeMap<&'static str, u16>,
    sequence: u32,
    written: u64,
    /// the protobuf encoding buffer, reused
    buf: Vec<u8>,
    frames: Frames,
    description: crate::robot_description::RobotDescription,
    scene: foxglove::messages::SceneUpdate,
    model: Arc<RobotModel>,
    info: RunInfo,
    path: Option<PathBuf>,
}

/// `name` of the foxglove.Log messages raised in a tick (the reader files them under that tick) and of
/// those that belong to the run as a whole.
pub const LOG_NAME_TICK: &str = "wbmpc.tick";
pub const LOG_NAME_RUN: &str = "wbmpc";

impl Logger {
    fn run(&mut self, rx: Receiver<Msg>) -> Result<(u64, u64), RecordError> {
        let mut first_error: Option<String> = None;
        if let Err(e) = self.start() {
            first_error = Some(e);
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
                    if let Some(live) = self.live.as_mut() {
                        live.tick(nanos(last_t));
                    }
                    r
                }
                Msg::Diagnostic { t, level, message } => self.log(t, LOG_NAME_RUN, level, &message),
                Msg::Image { t, png } => {
                    let image = CompressedImage {
                        timestamp: Some(timestamp(t)),
                        frame_id: "chase_camera".into(),
                        data: png.into(),
                        format: "png".into(),
                    };
                    self.put_proto(schema::CAMERA, t, &image)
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
                    if let Err(e) = self.log(last_t, LOG_NAME_RUN, level, &end) {
                        first_error.get_or_insert(e);
                    }
                    let r = self.put_json(schema::RUN_SUMMARY, last_t, &summary);
                    if let (Err(e), None) = (r, &first_error) {
                        first_error = Some(e);
                    }
                    break;
                }
            };
            if let (Err(e), None) = (r, &first_error) {
                tracing::warn!("recording {}: {e}", self.shown());
                first_error = Some(e);
            }
            // a closed chunk on disk at least every FLUSH_EVERY: a process killed before `finish`
            // (a second Ctrl-C) leaves a file whose chunks a streaming reader still reads
            if flushed.elapsed() >= FLUSH_EVERY {
                flushed = std::time::Instant::now();
                if let Some(w) = self.writer.as_mut() {
                    if let (Err(e), None) = (w.flush(), &first_error) {
                        first_error = Some(e.to_string());
                    }
                }
            }
        }
        if let Some(live) = self.live.as_mut() {
            live.stop();
        }
        if let Some(w) = self.writer.as_mut() {
            let finish = w.finish().map_err(|e| e.to_string());
            if let (Err(e), None) = (finish, &first_error) {
                first_error = Some(e);
            }
        }
        if let Some(message) = first_error {
            return Err(RecordError::Write {
                path: PathBuf::from(self.shown()),
                message,
            });
        }
        let bytes = self
            .path
            .as_ref()
            .and_then(|p| std::fs::metadata(p).ok())
            .map_or(0, |m| m.len());
        Ok((self.written, bytes))
    }

    fn shown(&self) -> String {
        self.path
            .as_ref()
            .map_or_else(|| "(live only)".to_string(), |p| p.display().to_string())
    }

    /// What is written once: the run's description, the URDF, the static transforms, the world.
    fn start(&mut self) -> Result<(), String> {
        let mut info = serde_json::to_value(&self.info).unwrap_or(Value::Null);
        info["format"] = json!(schema::RECORDING_FORMAT);
        self.put_json(schema::RUN_INFO, 0.0, &info)?;
        let urdf = schema::cdr_string(&self.description.urdf);
        self.put(schema::ROBOT_DESCRIPTION, 0.0, &urdf)?;
        let statics = self.frames.static_transforms();
        self.put_proto(schema::TF_STATIC, 0.0, &statics)?;
        let scene = std::mem::take(&mut self.scene);
        let r = self.put_proto(schema::WORLD_SCENE, 0.0, &scene);
        self.scene = scene;
        r?;
        let started = format!(
            "recording {} on {} ({} sim, world '{}')",
            self.info.behaviour, self.info.robot, self.info.sim, self.info.world
        );
        self.log(0.0, LOG_NAME_RUN, schema::LOG_INFO, &started)?;
        if !self.description.unresolved.is_empty() {
            let missing = format!(
                "/robot_description: {} mesh file(s) of {} were not found next to the URDF or in the \
                 search folders and keep their references (a viewer that cannot resolve them draws \
                 those links without geometry): {}",
                self.description.unresolved.len(),
                self.model.urdf_path().display(),
                self.description.unresolved.join(", ")
            );
            self.log(0.0, LOG_NAME_RUN, schema::LOG_WARNING, &missing)?;
        }
        Ok(())
    }

    /// One message on `topic` (already encoded as its channel says) to the file and the live view.
    fn put(&mut self, topic: &'static str, t: f64, data: &[u8]) -> Result<(), String> {
        if let Some(live) = self.live.as_mut() {
            live.publish(topic, data, nanos(t));
        }
        if let Some(w) = self.writer.as_mut() {
            self.sequence = self.sequence.wrapping_add(1);
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id: self.ids[topic],
                    sequence: self.sequence,
                    log_time: nanos(t),
                    publish_time: nanos(t),
                },
                data,
            )
            .map_err(|e| e.to_string())?;
        }
        self.written += 1;
        Ok(())
    }

    fn put_json(&mut self, topic: &'static str, t: f64, v: &Value) -> Result<(), String> {
        let data = serde_json::to_vec(v).map_err(|e| e.to_string())?;
        self.put(topic, t, &data)
    }

    fn put_proto(&mut self, topic: &'static str, t: f64, m: &impl Encode) -> Result<(), String> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        let r = m
            .encode(&mut buf)
            .map_err(|e| e.to_string())
            .and_then(|()| self.put(topic, t, &buf));
        self.buf = buf;
        r
    }

    fn log(&mut self, t: f64, name: &str, level: u8, message: &str) -> Result<(), String> {
        let log = Log {
            timestamp: Some(timestamp(t)),
            level: i32::from(level),
            message: message.to_string(),
            name: name.to_string(),
            file: String::new(),
            line: 0,
        };
        self.put_proto(schema::DIAGNOSTICS, t, &log)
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
        self.put_json(schema::JOINT_STATES, s.t, &joint_states)?;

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
        self.put_json(schema::TRACKING, s.t, &tracking)?;

        let tf = self.frames.transforms(s);
        self.put_proto(schema::TF, s.t, &tf)?;
        let joints = self.frames.joint_states(s);
        self.put_proto(schema::FOXGLOVE_JOINT_STATES, s.t, &joints)?;

        let predicted_ee = if nx == self.model.nx() {
            self.frames.predicted_ee(&s.predicted_x)
        } else {
            Vec::new()
        };
        let predicted_base = s.predicted_x.chunks_exact(nx.max(2)).map(|x| [x[0], x[1]]);
        let plan = plan_scene(
            s.t,
            &predicted_ee,
            &s.ee_reference_path,
            predicted_base,
            &s.base_reference_path,
        );
        self.put_proto(schema::MPC_PLAN, s.t, &plan)?;

        let predicted: Vec<Vec<f64>> = if nx > 0 {
            s.predicted_x
                .chunks_exact(nx)
                .map(|x| x.iter().map(|v| r6(*v)).collect())
                .collect()
        } else {
            Vec::new()
        };
        let predicted_ee: Vec<[f64; 3]> = predicted_ee
            .iter()
            .map(|p| [r6(p[0]), r6(p[1]), r6(p[2])])
            .collect();
        let solution = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "status": s.status_name(), "mode": s.mode.as_str(),
            "qp_iterations": s.qp_iterations, "solve_ms": s.solve_ms, "lm_damping": s.lm_damping,
            "prepare_ms": s.prepare_ms, "feedback_ms": s.feedback_ms, "qp_ms": s.qp_ms,
            "knot_dt_s": self.info.knot_dt_s,
            "predicted_x": predicted, "predicted_ee": predicted_ee,
        });
        self.put_json(schema::MPC_SOLUTION, s.t, &solution)?;

        let nk = self.info.n_knots.max(1);
        let rows: Vec<&[f64]> = s.weights.chunks(nk).collect();
        let w0: Vec<f64> = rows.iter().map(|r| r[0]).collect();
        let weights = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "tasks": self.info.task_names, "n_knots": self.info.n_knots,
            "w": rows, "w0": w0,
        });
        self.put_json(schema::MPC_WEIGHTS, s.t, &weights)?;

        let costs = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "tasks": self.info.task_names, "cost": s.task_costs,
        });
        self.put_json(schema::MPC_TASK_COSTS, s.t, &costs)?;

        let stage = json!({
            "timestamp": ts, "tick": k, "t": s.t,
            "stage": s.stage, "plan_version": s.plan_version,
        });
        self.put_json(schema::STAGE, s.t, &stage)?;

        if s.plan_version != self.plan_version {
            if !self.plan_version.is_empty() {
                let msg = format!("t = {:.2} s: plan {} takes over", s.t, s.plan_version);
                self.log(s.t, LOG_NAME_TICK, schema::LOG_INFO, &msg)?;
            }
            self.plan_version.clone_from(&s.plan_version);
        }
        for d in &s.diagnostics {
            self.log(d.t, LOG_NAME_TICK, d.level.foxglove(), &d.message)?;
        }
        Ok(())
    }
}

/// A JSON timestamp of wbmpc's own channels: {sec, nsec}.
fn stamp(t: f64) -> Value {
    let ts = timestamp(t);
    json!({"sec": ts.sec(), "nsec": ts.nsec()})
}

/// Rounded to 1e-6 (um, urad): enough to look at, and half the bytes of a full-precision number.
fn r6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn v3(p: &[f64; 3]) -> Value {
    json!({"x": p[0], "y": p[1], "z": p[2]})
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_timestamps_split_seconds_and_nanoseconds() {
        assert_eq!(stamp(1.25), json!({"sec": 1, "nsec": 250_000_000}));
        assert_eq!(stamp(-1.0), json!({"sec": 0, "nsec": 0}));
    }
}
