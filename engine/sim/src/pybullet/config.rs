//! How to start the simulator (`PybulletConfig`) and where its Python comes from (`venv_python`).
use std::path::{Path, PathBuf};
use std::process::{Command as ProcessCommand, Stdio};
use std::sync::Mutex;
use std::time::Duration;

use crate::backend::SimError;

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
