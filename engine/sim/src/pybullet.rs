//! The pybullet backend: drives `python -m wbmpc_sim.server` (sim/wbmpc_sim/) as a child process.
//! Frames are a 4-byte little-endian length and a JSON payload on the child's stdin/stdout, which the server moves
//! off fd 1 before importing pybullet. A reader thread turns the child's stdout into frames so every reply can have a
//! deadline; a second thread keeps the tail of its stderr for crash reports. A hung child is killed by its pid and
//! reaped; `Drop` does the same, so nothing outlives the backend.
use std::collections::{BTreeMap, VecDeque};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command as ProcessCommand, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::{DVector, Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use wbmpc_core::model::{BaseKind, RobotModel};
use wbmpc_core::world::World;

use crate::backend::{Command, Contact, GripperCommand, MeasuredState, SimBackend, SimError};

/// Protocol version this client speaks (sim/wbmpc_sim/protocol.py).
pub const PROTOCOL_VERSION: u32 = 1;
/// The simulator's physics step, s; a command lasts a whole number of them.
pub const DT_PHYSICS: f64 = 0.001;
const STDERR_LINES: usize = 40;
const MAX_FRAME: usize = 64 * 1024 * 1024;
/// Slack on joint positions reported by the simulator (its joint limits are soft constraints), rad.
const MEASURED_LIMIT_SLACK: f64 = 0.05;
/// Planar positions beyond this are not a robot on a floor any more, m.
const MEASURED_POSITION_MAX: f64 = 1.0e4;

/// How to start the simulator.
#[derive(Clone, Debug)]
pub struct PybulletConfig {
    /// the repository's `sim/` directory (holds setup_venv.sh and the wbmpc_sim package)
    pub sim_dir: PathBuf,
    /// the world file the simulator builds (the engine reads the same file)
    pub world: PathBuf,
    /// Python interpreter to use; None: the one `sim/setup_venv.sh` prints (creating the venv when missing)
    pub python: Option<PathBuf>,
    /// robot file given to the simulator; None: the engine model's own file. Only tests set it.
    pub sim_robot: Option<PathBuf>,
    /// open the pybullet GUI (needs a display)
    pub gui: bool,
    /// pace the simulation to wall-clock time
    pub realtime: bool,
    /// deadline for the child to start and send its handshake
    pub start_timeout: Duration,
    /// deadline for every reply after the handshake
    pub reply_timeout: Duration,
    /// extra environment for the child (e.g. WBMPC_SIM_FAULT in tests)
    pub env: Vec<(String, String)>,
}

impl PybulletConfig {
    /// Defaults: venv from setup_venv.sh, DIRECT mode, 30 s to start, 2 s per reply.
    pub fn new(sim_dir: impl Into<PathBuf>, world: impl Into<PathBuf>) -> Self {
        PybulletConfig {
            sim_dir: sim_dir.into(),
            world: world.into(),
            python: None,
            sim_robot: None,
            gui: false,
            realtime: false,
            start_timeout: Duration::from_secs(30),
            reply_timeout: Duration::from_secs(2),
            env: Vec::new(),
        }
    }
    pub fn python(mut self, python: impl Into<PathBuf>) -> Self {
        self.python = Some(python.into());
        self
    }
    pub fn gui(mut self, on: bool) -> Self {
        self.gui = on;
        self
    }
    pub fn realtime(mut self, on: bool) -> Self {
        self.realtime = on;
        self
    }
    pub fn reply_timeout(mut self, t: Duration) -> Self {
        self.reply_timeout = t;
        self
    }
    pub fn start_timeout(mut self, t: Duration) -> Self {
        self.start_timeout = t;
        self
    }
    pub fn env(mut self, key: &str, value: &str) -> Self {
        self.env.push((key.to_string(), value.to_string()));
        self
    }
    pub fn sim_robot(mut self, path: impl Into<PathBuf>) -> Self {
        self.sim_robot = Some(path.into());
        self
    }
}

/// Run `sim/setup_venv.sh` (creates the venv on first use, ~100 MB download) and return the Python it prints.
/// Concurrent calls (parallel tests) are serialised: two setup_venv.sh runs must not build the same venv at once.
pub fn venv_python(sim_dir: &Path) -> Result<PathBuf, SimError> {
    static SETUP: Mutex<()> = Mutex::new(());
    let _guard = SETUP.lock().unwrap_or_else(|e| e.into_inner());
    let script = sim_dir.join("setup_venv.sh");
    if !script.is_file() {
        return Err(SimError::Start(format!(
            "'{}' not found; fix: pass the repository's sim/ directory",
            script.display()
        )));
    }
    let out = ProcessCommand::new("bash")
        .arg(&script)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            SimError::Start(format!(
                "cannot run bash for '{}': {e}; fix: install bash",
                script.display()
            ))
        })?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stderr
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .trim()
        .to_string();
    if !out.status.success() {
        return Err(SimError::Start(format!(
            "'{}' failed ({}): {last}; fix: install Python 3.11 with venv and pip (e.g. 'apt-get install python3.11 \
             python3.11-venv'), then rerun 'bash {}'",
            script.display(),
            out.status,
            script.display()
        )));
    }
    let python = String::from_utf8_lossy(&out.stdout)
        .lines()
        .last()
        .unwrap_or("")
        .trim()
        .to_string();
    if python.is_empty() || !Path::new(&python).exists() {
        return Err(SimError::Start(format!(
            "'{}' printed no usable python ('{python}'); fix: delete the venv and rerun 'bash {}'",
            script.display(),
            script.display()
        )));
    }
    Ok(PathBuf::from(python))
}

// ---- wire messages

#[derive(Deserialize, Debug, Clone)]
pub struct JointRow {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub effort: f64,
}

#[derive(Deserialize, Debug, Clone)]
pub struct HelloJoints {
    pub arm: Vec<JointRow>,
    pub wheels: Vec<JointRow>,
    pub gripper: Vec<JointRow>,
}

#[derive(Deserialize, Debug, Clone)]
pub struct HelloBase {
    pub kind: String,
    pub wheel_radius_m: f64,
    pub track_width_m: f64,
}

#[derive(Deserialize, Debug, Clone)]
pub struct HelloWorldJoint {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
}

#[derive(Deserialize, Debug, Clone)]
pub struct HelloWorld {
    pub name: String,
    pub path: String,
    pub joints: Vec<HelloWorldJoint>,
    pub objects: Vec<String>,
}

/// The simulator's handshake.
#[derive(Deserialize, Debug, Clone)]
pub struct Hello {
    pub protocol: u32,
    pub pybullet_version: String,
    pub robot: String,
    pub urdf: String,
    pub base_link: String,
    pub ee_link: String,
    pub base: HelloBase,
    pub joints: HelloJoints,
    pub links: Vec<String>,
    pub nx: usize,
    pub nu: usize,
    pub dt_physics_s: f64,
    pub substeps_per_command: usize,
    pub world: HelloWorld,
}

#[derive(Deserialize, Debug)]
struct StateMsg {
    t: f64,
    x: Vec<f64>,
    world_joints: BTreeMap<String, f64>,
    grasped: bool,
    contacts: Vec<Contact>,
}

#[derive(Deserialize, Debug)]
struct PoseMsg {
    position: [f64; 3],
    quaternion_xyzw: [f64; 4],
}

#[derive(Deserialize, Debug)]
#[serde(tag = "type", rename_all = "snake_case")]
enum Reply {
    Hello(Box<Hello>),
    State(StateMsg),
    Error {
        #[serde(default)]
        kind: String,
        message: String,
    },
    Ok {},
    Pong {},
    Bye {},
    Frames {
        frames: BTreeMap<String, PoseMsg>,
    },
    Aabbs {
        aabbs: Vec<Aabb>,
    },
    Camera {
        width: u32,
        height: u32,
        data_base64: String,
        render_ms: f64,
    },
}

#[derive(Serialize)]
struct StepReq<'a> {
    op: &'static str,
    u: &'a [f64],
    x_ref: &'a [f64],
    gripper: GripperCommand,
    dt: f64,
}

#[derive(Serialize)]
struct ResetReq<'a> {
    op: &'static str,
    x: &'a [f64],
    world_joints: BTreeMap<&'a str, f64>,
}

#[derive(Serialize)]
struct ForceReq<'a> {
    op: &'static str,
    link: &'a str,
    force_n: [f64; 3],
    duration_s: f64,
}

#[derive(Serialize)]
struct CameraReq {
    op: &'static str,
    width: u32,
    height: u32,
}

#[derive(Serialize)]
struct OpReq {
    op: &'static str,
}

/// An obstacle's axis-aligned bounding box in pybullet (padded by Bullet's collision margin, a few cm).
#[derive(Deserialize, Debug, Clone)]
pub struct Aabb {
    /// object name, or "door/wall", "door/leaf", "door/handle"
    pub name: String,
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

/// One RGB frame from the TinyRenderer.
#[derive(Clone, Debug)]
pub struct CameraFrame {
    pub width: u32,
    pub height: u32,
    /// row-major RGB, 3 bytes per pixel
    pub rgb: Vec<u8>,
    pub render_ms: f64,
}

// ---- the backend

/// The pybullet robot. Construct with [`PybulletSim::start`].
pub struct PybulletSim {
    model: Arc<RobotModel>,
    world: World,
    python: PathBuf,
    child: Child,
    pid: u32,
    stdin: Option<ChildStdin>,
    frames: Receiver<Result<Vec<u8>, String>>,
    stderr_tail: Arc<Mutex<VecDeque<String>>>,
    stderr_thread: Option<JoinHandle<()>>,
    reply_timeout: Duration,
    hello: Hello,
    /// set once the child is gone or unusable; every later call returns this reason
    failed: Option<String>,
    send_buf: Vec<u8>,
}

impl PybulletSim {
    /// Validate the world file, find (or create) the venv, start the server and check its handshake against the
    /// engine's robot model.
    pub fn start(model: Arc<RobotModel>, config: &PybulletConfig) -> Result<PybulletSim, SimError> {
        let world = World::load(&config.world).map_err(|e| {
            SimError::Start(format!(
                "{e}; fix: correct the file or use one of {}/worlds/*.toml",
                config.sim_dir.display()
            ))
        })?;
        let python = match &config.python {
            Some(p) => p.clone(),
            None => venv_python(&config.sim_dir)?,
        };
        let robot_toml = config
            .sim_robot
            .clone()
            .unwrap_or_else(|| model.toml_path().to_path_buf());
        let mut pythonpath = config.sim_dir.clone().into_os_string();
        if let Some(old) = std::env::var_os("PYTHONPATH") {
            pythonpath.push(":");
            pythonpath.push(old);
        }
        let mut cmd = ProcessCommand::new(&python);
        cmd.arg("-m")
            .arg("wbmpc_sim.server")
            .arg("--robot")
            .arg(&robot_toml)
            .arg("--world")
            .arg(&config.world)
            .env("PYTHONPATH", pythonpath)
            .env("PYTHONUNBUFFERED", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if config.gui {
            cmd.arg("--gui");
        }
        if config.realtime {
            cmd.arg("--realtime");
        }
        for (k, v) in &config.env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().map_err(|e| {
            SimError::Start(format!(
                "cannot run python '{}': {e}; fix: install Python 3.11 and run 'bash {}/setup_venv.sh'",
                python.display(),
                config.sim_dir.display()
            ))
        })?;
        let pid = child.id();
        let stdin = child.stdin.take();
        let stdout = child.stdout.take().expect("stdout was piped");
        let stderr = child.stderr.take().expect("stderr was piped");
        let (tx, frames) = mpsc::channel();
        std::thread::Builder::new()
            .name(format!("pybullet-{pid}-stdout"))
            .spawn(move || read_frames(stdout, tx))
            .map_err(|e| SimError::Start(format!("cannot start the reader thread: {e}")))?;
        let stderr_tail = Arc::new(Mutex::new(VecDeque::with_capacity(STDERR_LINES)));
        let tail = Arc::clone(&stderr_tail);
        let stderr_thread = std::thread::Builder::new()
            .name(format!("pybullet-{pid}-stderr"))
            .spawn(move || keep_tail(stderr, tail))
            .map_err(|e| SimError::Start(format!("cannot start the stderr thread: {e}")))?;
        let placeholder = Hello {
            protocol: 0,
            pybullet_version: String::new(),
            robot: String::new(),
            urdf: String::new(),
            base_link: String::new(),
            ee_link: String::new(),
            base: HelloBase {
                kind: String::new(),
                wheel_radius_m: 0.0,
                track_width_m: 0.0,
            },
            joints: HelloJoints {
                arm: Vec::new(),
                wheels: Vec::new(),
                gripper: Vec::new(),
            },
            links: Vec::new(),
            nx: 0,
            nu: 0,
            dt_physics_s: 0.0,
            substeps_per_command: 0,
            world: HelloWorld {
                name: String::new(),
                path: String::new(),
                joints: Vec::new(),
                objects: Vec::new(),
            },
        };
        let mut sim = PybulletSim {
            model,
            world,
            python,
            child,
            pid,
            stdin,
            frames,
            stderr_tail,
            stderr_thread: Some(stderr_thread),
            reply_timeout: config.reply_timeout,
            hello: placeholder,
            failed: None,
            send_buf: Vec::with_capacity(4096),
        };
        let hello = match sim.receive(config.start_timeout)? {
            Reply::Hello(h) => *h,
            Reply::Error { kind, message } => {
                let reason = match kind.as_str() {
                    "pybullet_missing" => format!(
                        "{message}; fix: run 'bash {}/setup_venv.sh' (installs sim/requirements.txt) or pass its python",
                        config.sim_dir.display()
                    ),
                    _ => message,
                };
                sim.kill();
                return Err(SimError::Start(reason));
            }
            other => {
                sim.kill();
                return Err(SimError::Protocol(format!(
                    "expected a hello from the simulator, got {other:?}"
                )));
            }
        };
        if let Err(e) = check_hello(&sim.model, &sim.world, &hello) {
            sim.kill();
            return Err(e);
        }
        sim.hello = hello;
        Ok(sim)
    }

    /// The simulator's handshake (pybullet version, joint table, world).
    pub fn hello(&self) -> &Hello {
        &self.hello
    }
    pub fn world(&self) -> &World {
        &self.world
    }
    pub fn pid(&self) -> u32 {
        self.pid
    }
    pub fn python(&self) -> &Path {
        &self.python
    }

    /// Reset with world joint angles too (e.g. the door at 1.0 rad).
    pub fn reset_with(
        &mut self,
        x0: &DVector<f64>,
        world_joints: &[(&str, f64)],
    ) -> Result<MeasuredState, SimError> {
        self.check_x(x0, "reset state")?;
        let req = ResetReq {
            op: "reset",
            x: x0.as_slice(),
            world_joints: world_joints.iter().copied().collect(),
        };
        self.send(&req)?;
        match self.receive(self.reply_timeout)? {
            Reply::State(s) => self.measured(s),
            Reply::Error { message, .. } => Err(SimError::InvalidCommand(message)),
            other => Err(self.unexpected("reset", other)),
        }
    }

    /// World poses the physics reports: base_link, the EE link, `door/hinge`, `door/handle`.
    pub fn frames(&mut self) -> Result<Vec<(String, Isometry3<f64>)>, SimError> {
        self.send(&OpReq { op: "frames" })?;
        match self.receive(self.reply_timeout)? {
            Reply::Frames { frames } => Ok(frames
                .into_iter()
                .map(|(name, p)| {
                    let [x, y, z, w] = p.quaternion_xyzw;
                    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
                    (
                        name,
                        Isometry3::from_parts(
                            Translation3::new(p.position[0], p.position[1], p.position[2]),
                            q,
                        ),
                    )
                })
                .collect()),
            Reply::Error { message, .. } => Err(SimError::Protocol(message)),
            other => Err(self.unexpected("frames", other)),
        }
    }

    /// Bounding boxes of every obstacle as the physics has them, in a fixed order (bodies as built: boxes,
    /// cylinders, the two wall pieces, then the door leaf and handle).
    pub fn aabbs(&mut self) -> Result<Vec<Aabb>, SimError> {
        self.send(&OpReq { op: "aabbs" })?;
        match self.receive(self.reply_timeout)? {
            Reply::Aabbs { aabbs } => Ok(aabbs),
            Reply::Error { message, .. } => Err(SimError::Protocol(message)),
            other => Err(self.unexpected("aabbs", other)),
        }
    }

    /// A TinyRenderer frame (tens of ms: never call it in the control path).
    pub fn camera(&mut self, width: u32, height: u32) -> Result<CameraFrame, SimError> {
        self.send(&CameraReq {
            op: "camera",
            width,
            height,
        })?;
        match self.receive(self.reply_timeout.max(Duration::from_secs(5)))? {
            Reply::Camera {
                width,
                height,
                data_base64,
                render_ms,
            } => {
                let rgb = decode_base64(&data_base64)
                    .ok_or_else(|| SimError::Protocol("camera frame is not valid base64".into()))?;
                if rgb.len() != (width * height * 3) as usize {
                    return Err(SimError::Protocol(format!(
                        "camera frame has {} bytes for {width}x{height}",
                        rgb.len()
                    )));
                }
                Ok(CameraFrame {
                    width,
                    height,
                    rgb,
                    render_ms,
                })
            }
            Reply::Error { message, .. } => Err(SimError::InvalidCommand(message)),
            other => Err(self.unexpected("camera", other)),
        }
    }

    /// Round trip of an empty request (protocol latency).
    pub fn ping(&mut self) -> Result<Duration, SimError> {
        let t0 = Instant::now();
        self.send(&OpReq { op: "ping" })?;
        match self.receive(self.reply_timeout)? {
            Reply::Pong {} => Ok(t0.elapsed()),
            other => Err(self.unexpected("ping", other)),
        }
    }

    // ---- internals

    fn check_x(&self, x: &DVector<f64>, what: &str) -> Result<(), SimError> {
        if x.len() != self.model.nx() {
            return Err(SimError::InvalidCommand(format!(
                "{what} has {} entries, the robot has {}",
                x.len(),
                self.model.nx()
            )));
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(SimError::InvalidCommand(format!(
                "{what} entry {i} is {}",
                x[i]
            )));
        }
        Ok(())
    }

    fn measured(&self, s: StateMsg) -> Result<MeasuredState, SimError> {
        validate_state(&self.model, s)
    }

    fn unexpected(&self, what: &str, reply: Reply) -> SimError {
        SimError::Protocol(format!("unexpected reply to {what}: {reply:?}"))
    }

    fn send<T: Serialize>(&mut self, msg: &T) -> Result<(), SimError> {
        if let Some(reason) = &self.failed {
            return Err(SimError::Protocol(format!(
                "the simulator is no longer usable: {reason}"
            )));
        }
        self.send_buf.clear();
        self.send_buf.extend_from_slice(&[0; 4]);
        serde_json::to_writer(&mut self.send_buf, msg)
            .map_err(|e| SimError::Protocol(format!("encode: {e}")))?;
        let n = (self.send_buf.len() - 4) as u32;
        self.send_buf[..4].copy_from_slice(&n.to_le_bytes());
        let Some(stdin) = self.stdin.as_mut() else {
            return Err(SimError::Protocol("the simulator's input is closed".into()));
        };
        let res = stdin.write_all(&self.send_buf).and_then(|_| stdin.flush());
        if res.is_err() {
            // the child is gone (broken pipe): report it like a crash
            return Err(self.crashed());
        }
        Ok(())
    }

    fn receive(&mut self, deadline: Duration) -> Result<Reply, SimError> {
        if let Some(reason) = &self.failed {
            return Err(SimError::Protocol(format!(
                "the simulator is no longer usable: {reason}"
            )));
        }
        match self.frames.recv_timeout(deadline) {
            Ok(Ok(bytes)) => serde_json::from_slice(&bytes).map_err(|e| {
                let reason = format!("bad frame from the simulator: {e}");
                self.failed = Some(reason.clone());
                self.kill();
                SimError::Protocol(reason)
            }),
            Ok(Err(_)) | Err(RecvTimeoutError::Disconnected) => Err(self.crashed()),
            Err(RecvTimeoutError::Timeout) => {
                self.kill();
                let ms = deadline.as_millis() as u64;
                self.failed = Some(format!("no reply within {ms} ms"));
                Err(SimError::Timeout {
                    deadline_ms: ms,
                    pid: self.pid,
                })
            }
        }
    }

    /// The child closed its output: wait for its exit status (killing it after 2 s) and collect its stderr tail.
    fn crashed(&mut self) -> SimError {
        let t0 = Instant::now();
        let status = loop {
            match self.child.try_wait() {
                Ok(Some(st)) => break st.to_string(),
                Ok(None) if t0.elapsed() < Duration::from_secs(2) => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                Ok(None) => {
                    self.kill();
                    break "closed its output and was killed".to_string();
                }
                Err(e) => break format!("unknown status: {e}"),
            }
        };
        // the stderr thread ends at EOF once the child is gone
        if let Some(h) = self.stderr_thread.take() {
            let _ = h.join();
        }
        let tail = self
            .stderr_tail
            .lock()
            .map(|t| t.iter().cloned().collect::<Vec<_>>().join("\n"))
            .unwrap_or_default();
        self.failed = Some(format!("simulator exited ({status})"));
        SimError::Crashed {
            status,
            stderr_tail: tail,
        }
    }

    fn kill(&mut self) {
        self.stdin.take();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl SimBackend for PybulletSim {
    fn name(&self) -> &'static str {
        "pybullet"
    }

    fn reset(&mut self, x0: &DVector<f64>) -> Result<MeasuredState, SimError> {
        self.reset_with(x0, &[])
    }

    fn step(&mut self, cmd: &Command, dt: f64) -> Result<MeasuredState, SimError> {
        let nu = self.model.nu();
        if cmd.u.len() != nu {
            return Err(SimError::InvalidCommand(format!(
                "command has {} controls, the robot has {nu}",
                cmd.u.len()
            )));
        }
        if let Some(i) = cmd.u.iter().position(|v| !v.is_finite()) {
            return Err(SimError::InvalidCommand(format!(
                "control {i} is {}",
                cmd.u[i]
            )));
        }
        self.check_x(&cmd.x_ref, "x_ref")?;
        let n = (dt / DT_PHYSICS).round();
        if !(dt.is_finite() && n >= 1.0 && (n * DT_PHYSICS - dt).abs() < 1e-9) {
            return Err(SimError::InvalidCommand(format!(
                "dt = {dt} s must be a positive multiple of {DT_PHYSICS} s"
            )));
        }
        let req = StepReq {
            op: "step",
            u: cmd.u.as_slice(),
            x_ref: cmd.x_ref.as_slice(),
            gripper: cmd.gripper,
            dt,
        };
        self.send(&req)?;
        match self.receive(self.reply_timeout)? {
            Reply::State(s) => self.measured(s),
            Reply::Error { kind, message } if kind == "physics" => {
                Err(SimError::InvalidState(message))
            }
            Reply::Error { message, .. } => Err(SimError::InvalidCommand(message)),
            other => Err(self.unexpected("step", other)),
        }
    }

    fn apply_force(
        &mut self,
        link: &str,
        force_n: [f64; 3],
        duration_s: f64,
    ) -> Result<bool, SimError> {
        if force_n.iter().any(|f| !f.is_finite()) || !(duration_s.is_finite() && duration_s > 0.0) {
            return Err(SimError::InvalidCommand(format!(
                "force {force_n:?} N for {duration_s} s must be finite with a positive duration"
            )));
        }
        self.send(&ForceReq {
            op: "force",
            link,
            force_n,
            duration_s,
        })?;
        match self.receive(self.reply_timeout)? {
            Reply::Ok {} => Ok(true),
            Reply::Error { message, .. } => Err(SimError::InvalidCommand(message)),
            other => Err(self.unexpected("force", other)),
        }
    }
}

impl Drop for PybulletSim {
    fn drop(&mut self) {
        if self.failed.is_none() && self.stdin.is_some() {
            // polite first: a closed input makes the server exit by itself
            let _ = self.send(&OpReq { op: "close" });
            self.stdin.take();
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_millis(500) {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        self.kill();
    }
}

/// Joint names and limits, base and world must agree between the engine and the simulator.
fn check_hello(model: &RobotModel, world: &World, hello: &Hello) -> Result<(), SimError> {
    if hello.protocol != PROTOCOL_VERSION {
        return Err(SimError::Protocol(format!(
            "simulator speaks protocol {}, this engine {PROTOCOL_VERSION}; fix: use the sim/ directory of this checkout",
            hello.protocol
        )));
    }
    let mismatch = |what: String| Err(SimError::Mismatch(what));
    let engine = model.arm_joints();
    if engine.len() != hello.joints.arm.len() {
        return mismatch(format!(
            "the engine's robot '{}' has {} arm joints, the simulator's '{}' has {}",
            model.name(),
            engine.len(),
            hello.robot,
            hello.joints.arm.len()
        ));
    }
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()));
    for (i, (e, s)) in engine.iter().zip(&hello.joints.arm).enumerate() {
        if e.name != s.name {
            return mismatch(format!(
                "arm joint {i} is '{}' in the engine but '{}' in the simulator",
                e.name, s.name
            ));
        }
        if !close(e.lower, s.lower) || !close(e.upper, s.upper) {
            return mismatch(format!(
                "joint '{}' limits are [{}, {}] rad in the engine ({}) but [{}, {}] rad in the simulator ({})",
                e.name,
                e.lower,
                e.upper,
                model.urdf_path().display(),
                s.lower,
                s.upper,
                hello.urdf
            ));
        }
        if !close(e.velocity, s.velocity) {
            return mismatch(format!(
                "joint '{}' velocity limit is {} rad/s in the engine but {} rad/s in the simulator",
                e.name, e.velocity, s.velocity
            ));
        }
    }
    match model.base() {
        BaseKind::DiffDrive {
            wheel_radius,
            track_width,
        } => {
            if hello.base.kind != "diff-drive"
                || !close(*wheel_radius, hello.base.wheel_radius_m)
                || !close(*track_width, hello.base.track_width_m)
            {
                return mismatch(format!(
                    "the engine has a diff-drive base (R = {wheel_radius} m, L = {track_width} m), the simulator a \
                     '{}' base (R = {} m, L = {} m)",
                    hello.base.kind, hello.base.wheel_radius_m, hello.base.track_width_m
                ));
            }
            let names: Vec<&str> = hello
                .joints
                .wheels
                .iter()
                .map(|w| w.name.as_str())
                .collect();
            let want: Vec<&str> = model.wheel_joints().iter().map(|s| s.as_str()).collect();
            if names != want {
                return mismatch(format!(
                    "wheel joints are {want:?} in the engine but {names:?} in the simulator"
                ));
            }
        }
        BaseKind::Omni => {
            if hello.base.kind != "omni" {
                return mismatch(format!(
                    "the engine has an omni base, the simulator a '{}' base",
                    hello.base.kind
                ));
            }
        }
    }
    if hello.nx != model.nx() || hello.nu != model.nu() {
        return mismatch(format!(
            "state/control sizes are {}/{} in the engine but {}/{} in the simulator",
            model.nx(),
            model.nu(),
            hello.nx,
            hello.nu
        ));
    }
    if hello.ee_link != model.ee_link() {
        return mismatch(format!(
            "end effector is '{}' in the engine but '{}' in the simulator",
            model.ee_link(),
            hello.ee_link
        ));
    }
    let want: Vec<&str> = world.joint_names();
    let have: Vec<&str> = hello.world.joints.iter().map(|j| j.name.as_str()).collect();
    if hello.world.name != world.name || want != have {
        return mismatch(format!(
            "world '{}' with joints {want:?} in the engine but '{}' with {have:?} in the simulator",
            world.name, hello.world.name
        ));
    }
    Ok(())
}

/// Refuse a measured state that is not a robot on a floor: wrong size, NaN/inf, joints far outside their limits.
fn validate_state(model: &RobotModel, s: StateMsg) -> Result<MeasuredState, SimError> {
    let nx = model.nx();
    if s.x.len() != nx {
        return Err(SimError::InvalidState(format!(
            "state has {} entries, the robot has {nx}",
            s.x.len()
        )));
    }
    if !s.t.is_finite() {
        return Err(SimError::InvalidState(format!("time is {}", s.t)));
    }
    if let Some(i) = s.x.iter().position(|v| !v.is_finite()) {
        return Err(SimError::InvalidState(format!(
            "state entry {i} is {}",
            s.x[i]
        )));
    }
    if s.x[0].abs() > MEASURED_POSITION_MAX || s.x[1].abs() > MEASURED_POSITION_MAX {
        return Err(SimError::InvalidState(format!(
            "base position ({}, {}) m is out of range",
            s.x[0], s.x[1]
        )));
    }
    for (j, joint) in model.arm_joints().iter().enumerate() {
        let q = s.x[3 + j];
        if q < joint.lower - MEASURED_LIMIT_SLACK || q > joint.upper + MEASURED_LIMIT_SLACK {
            return Err(SimError::InvalidState(format!(
                "joint '{}' at {q} rad is outside its limits [{}, {}]",
                joint.name, joint.lower, joint.upper
            )));
        }
    }
    for (name, angle) in &s.world_joints {
        if !angle.is_finite() {
            return Err(SimError::InvalidState(format!(
                "world joint '{name}' is {angle}"
            )));
        }
    }
    if let Some(c) = s.contacts.iter().find(|c| !c.normal_force_n.is_finite()) {
        return Err(SimError::InvalidState(format!(
            "contact force on '{}' is {}",
            c.robot_link, c.normal_force_n
        )));
    }
    Ok(MeasuredState {
        t: s.t,
        x: DVector::from_vec(s.x),
        world_joints: s.world_joints.into_iter().collect(),
        grasped: s.grasped,
        contacts: s.contacts,
    })
}

fn read_frames(mut stdout: impl Read, tx: mpsc::Sender<Result<Vec<u8>, String>>) {
    loop {
        let mut head = [0u8; 4];
        if let Err(e) = stdout.read_exact(&mut head) {
            let _ = tx.send(Err(format!("simulator output closed: {e}")));
            return;
        }
        let n = u32::from_le_bytes(head) as usize;
        if n > MAX_FRAME {
            let _ = tx.send(Err(format!("frame of {n} bytes exceeds {MAX_FRAME}")));
            return;
        }
        let mut body = vec![0u8; n];
        if let Err(e) = stdout.read_exact(&mut body) {
            let _ = tx.send(Err(format!("simulator output closed mid-frame: {e}")));
            return;
        }
        if tx.send(Ok(body)).is_err() {
            return; // the backend is gone
        }
    }
}

fn keep_tail(stderr: impl Read, tail: Arc<Mutex<VecDeque<String>>>) {
    let reader = BufReader::new(stderr);
    for line in reader.split(b'\n') {
        let Ok(line) = line else { return };
        let text = String::from_utf8_lossy(&line).trim_end().to_string();
        if let Ok(mut t) = tail.lock() {
            if t.len() == STDERR_LINES {
                t.pop_front();
            }
            t.push_back(text);
        }
    }
}

fn decode_base64(s: &str) -> Option<Vec<u8>> {
    fn val(c: u8) -> Option<u32> {
        match c {
            b'A'..=b'Z' => Some((c - b'A') as u32),
            b'a'..=b'z' => Some((c - b'a' + 26) as u32),
            b'0'..=b'9' => Some((c - b'0' + 52) as u32),
            b'+' => Some(62),
            b'/' => Some(63),
            _ => None,
        }
    }
    let bytes = s.as_bytes();
    if bytes.len() % 4 != 0 {
        return None;
    }
    let mut out = Vec::with_capacity(bytes.len() / 4 * 3);
    for chunk in bytes.chunks(4) {
        let pad = chunk.iter().rev().take_while(|&&c| c == b'=').count();
        if pad > 2 {
            return None;
        }
        let mut acc = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            let v = if i >= 4 - pad { 0 } else { val(c)? };
            acc = (acc << 6) | v;
        }
        out.push((acc >> 16) as u8);
        if pad < 2 {
            out.push((acc >> 8) as u8);
        }
        if pad < 1 {
            out.push(acc as u8);
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> RobotModel {
        let toml =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots/panda-diffdrive.toml");
        RobotModel::load(&toml).unwrap()
    }

    fn state(x: Vec<f64>) -> StateMsg {
        StateMsg {
            t: 0.5,
            x,
            world_joints: BTreeMap::new(),
            grasped: false,
            contacts: Vec::new(),
        }
    }

    #[test]
    fn measured_states_are_validated() {
        let m = model();
        let good: Vec<f64> = m.default_state().iter().copied().collect();
        let ok = validate_state(&m, state(good.clone())).unwrap();
        assert_eq!(ok.x.as_slice(), good.as_slice());
        let cases: Vec<(Vec<f64>, &str)> = vec![
            (good[..9].to_vec(), "9 entries"),
            (
                {
                    let mut x = good.clone();
                    x[2] = f64::NAN;
                    x
                },
                "entry 2",
            ),
            (
                {
                    let mut x = good.clone();
                    x[0] = 1e9;
                    x
                },
                "out of range",
            ),
            (
                {
                    let mut x = good.clone();
                    x[3 + 3] = 0.3;
                    x
                },
                "panda_joint4",
            ),
        ];
        for (x, needle) in cases {
            let err = validate_state(&m, state(x)).unwrap_err();
            assert!(
                matches!(err, SimError::InvalidState(_)) && err.to_string().contains(needle),
                "{err}"
            );
        }
        let mut s = state(good.clone());
        s.world_joints.insert("door/hinge".into(), f64::INFINITY);
        assert!(validate_state(&m, s)
            .unwrap_err()
            .to_string()
            .contains("door/hinge"));
        let mut s = state(good);
        s.t = f64::NAN;
        assert!(matches!(
            validate_state(&m, s),
            Err(SimError::InvalidState(_))
        ));
    }

    #[test]
    fn replies_parse() {
        let r: Reply =
            serde_json::from_str(r#"{"type":"error","kind":"command","message":"no"}"#).unwrap();
        assert!(matches!(r, Reply::Error { .. }));
        let r: Reply = serde_json::from_str(
            r#"{"type":"state","t":0.01,"x":[0,0,0],"world_joints":{"door/hinge":0.1},"grasped":true,
               "contacts":[{"robot_link":"panda_hand","other":"door/leaf","normal_force_n":3.0}],"qd":[]}"#,
        )
        .unwrap();
        let Reply::State(s) = r else { panic!() };
        assert!(s.grasped && s.contacts[0].other == "door/leaf");
        assert!(serde_json::from_str::<Reply>(r#"{"type":"surprise"}"#).is_err());
    }

    #[test]
    fn base64_round_trips() {
        assert_eq!(decode_base64("TWFu").unwrap(), b"Man");
        assert_eq!(decode_base64("TWE=").unwrap(), b"Ma");
        assert_eq!(decode_base64("TQ==").unwrap(), b"M");
        assert!(decode_base64("TQ=").is_none());
        assert!(decode_base64("T!==").is_none());
    }
}
