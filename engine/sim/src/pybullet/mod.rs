//! The pybullet backend: drives `python -m wbmpc_sim.server` (sim/wbmpc_sim/) as a child process.
//! `config`: how to start it; `protocol`: the frames and messages; `child`: the process, its reader threads and
//! deadlines; `validate`: the handshake against the engine's model and every measured state.
mod child;
mod config;
mod protocol;
mod validate;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command as ProcessCommand;
use std::sync::Arc;
use std::time::{Duration, Instant};

use base64::engine::general_purpose::STANDARD;
use base64::Engine as _;
use nalgebra::{DVector, Isometry3, Quaternion, Translation3, UnitQuaternion};
use wbmpc_core::model::RobotModel;
use wbmpc_core::world::World;

use crate::backend::{Command, MeasuredState, SimBackend, SimError};
use child::ChildProcess;
pub use config::{venv_python, PybulletConfig};
pub use protocol::{
    Aabb, CameraFrame, Hello, HelloBase, HelloJoints, HelloWorld, HelloWorldJoint, JointRow,
    PROTOCOL_VERSION,
};
use protocol::{Reply, Request, StateMsg};

/// The simulator's physics step, s; a command lasts a whole number of them.
pub const DT_PHYSICS: f64 = 0.001;

/// The pybullet robot. Construct with [`PybulletSim::start`].
pub struct PybulletSim {
    model: Arc<RobotModel>,
    world: World,
    python: PathBuf,
    proc: ChildProcess,
    reply_timeout: Duration,
    hello: Hello,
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
            .arg("--limit-tolerance-rad")
            .arg(wbmpc_core::model::JOINT_LIMIT_TOLERANCE_RAD.to_string())
            .env("PYTHONPATH", pythonpath)
            .env("PYTHONUNBUFFERED", "1");
        if config.gui {
            cmd.arg("--gui");
        }
        if config.realtime {
            cmd.arg("--realtime");
        }
        for (k, v) in &config.env {
            cmd.env(k, v);
        }
        let mut proc = ChildProcess::spawn(cmd, &python, &config.sim_dir)?;
        // every early return below drops `proc`, which kills the child
        let hello = match proc.receive(config.start_timeout)? {
            Reply::Hello(h) => *h,
            Reply::Error { kind, message } => {
                let reason = match kind.as_str() {
                    "pybullet_missing" => format!(
                        "{message}; fix: run 'bash {}/setup_venv.sh' (installs sim/requirements.txt) or pass its python",
                        config.sim_dir.display()
                    ),
                    _ => message,
                };
                proc.kill();
                return Err(SimError::Start(reason));
            }
            other => {
                proc.kill();
                return Err(SimError::Protocol(format!(
                    "expected a hello from the simulator, got {other:?}"
                )));
            }
        };
        if let Err(e) = validate::check_hello(&model, &world, &hello) {
            proc.kill();
            return Err(e);
        }
        Ok(PybulletSim {
            model,
            world,
            python,
            proc,
            reply_timeout: config.reply_timeout,
            hello,
        })
    }

    /// The simulator's handshake (pybullet version, joint table, world).
    pub fn hello(&self) -> &Hello {
        &self.hello
    }
    pub fn world(&self) -> &World {
        &self.world
    }
    pub fn pid(&self) -> u32 {
        self.proc.pid()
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
        let world_joints: BTreeMap<&str, f64> = world_joints.iter().copied().collect();
        match self.call(&Request::Reset {
            x: x0.as_slice(),
            world_joints,
        })? {
            Reply::State(s) => self.measured(s),
            Reply::Error { message, .. } => Err(SimError::InvalidCommand(message)),
            other => Err(unexpected("reset", other)),
        }
    }

    /// World poses the physics reports: base_link, the EE frame, `door/hinge`, `door/handle`.
    pub fn frames(&mut self) -> Result<Vec<(String, Isometry3<f64>)>, SimError> {
        match self.call(&Request::Frames)? {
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
            other => Err(unexpected("frames", other)),
        }
    }

    /// Bounding boxes of every obstacle as the physics has them, in a fixed order (bodies as built: boxes,
    /// cylinders, the two wall pieces, then the door leaf and handle).
    pub fn aabbs(&mut self) -> Result<Vec<Aabb>, SimError> {
        match self.call(&Request::Aabbs)? {
            Reply::Aabbs { aabbs } => Ok(aabbs),
            Reply::Error { message, .. } => Err(SimError::Protocol(message)),
            other => Err(unexpected("aabbs", other)),
        }
    }

    /// A TinyRenderer frame (tens of ms: never call it in the control path).
    pub fn camera(&mut self, width: u32, height: u32) -> Result<CameraFrame, SimError> {
        self.proc.send(&Request::Camera { width, height })?;
        match self
            .proc
            .receive(self.reply_timeout.max(Duration::from_secs(5)))?
        {
            Reply::Camera {
                width,
                height,
                data_base64,
                render_ms,
            } => {
                let rgb = STANDARD.decode(&data_base64).map_err(|e| {
                    SimError::Protocol(format!("camera frame is not valid base64: {e}"))
                })?;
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
            other => Err(unexpected("camera", other)),
        }
    }

    /// Round trip of an empty request (protocol latency).
    pub fn ping(&mut self) -> Result<Duration, SimError> {
        let t0 = Instant::now();
        match self.call(&Request::Ping)? {
            Reply::Pong {} => Ok(t0.elapsed()),
            other => Err(unexpected("ping", other)),
        }
    }

    // ---- internals

    /// One request, its reply within the reply deadline.
    fn call(&mut self, req: &Request) -> Result<Reply, SimError> {
        self.proc.send(req)?;
        self.proc.receive(self.reply_timeout)
    }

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
        validate::validate_state(&self.model, s)
    }
}

fn unexpected(what: &str, reply: Reply) -> SimError {
    SimError::Protocol(format!("unexpected reply to {what}: {reply:?}"))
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
        match self.call(&Request::Step {
            u: cmd.u.as_slice(),
            x_ref: cmd.x_ref.as_slice(),
            gripper: cmd.gripper,
            dt,
        })? {
            Reply::State(s) => self.measured(s),
            Reply::Error { kind, message } if kind == "physics" => {
                Err(SimError::InvalidState(message))
            }
            Reply::Error { message, .. } => Err(SimError::InvalidCommand(message)),
            other => Err(unexpected("step", other)),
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
        match self.call(&Request::Force {
            link,
            force_n,
            duration_s,
        })? {
            Reply::Ok {} => Ok(true),
            Reply::Error { message, .. } => Err(SimError::InvalidCommand(message)),
            other => Err(unexpected("force", other)),
        }
    }
}
