//! Shared helpers: the project root, the robot, the Python venv.
#![allow(dead_code)]
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, OnceLock};
use wbmpc_core::model::RobotModel;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

pub fn panda() -> Arc<RobotModel> {
    Arc::new(RobotModel::resolve("panda-diffdrive", &root().join("sim/robots")).unwrap())
}

/// Every robot file shipped in sim/robots/, sorted.
pub fn robot_files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join("sim/robots"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    v.sort();
    v
}

/// The venv python with pybullet (created by sim/setup_venv.sh on first use).
pub fn venv_python() -> PathBuf {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        if let Ok(p) = std::env::var("WBMPC_VENV_PYTHON") {
            return PathBuf::from(p);
        }
        let out = Command::new("bash")
            .arg(root().join("sim/setup_venv.sh"))
            .output()
            .expect("run sim/setup_venv.sh");
        assert!(
            out.status.success(),
            "sim/setup_venv.sh failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
    })
    .clone()
}

/// The wbmpc binary built for these tests.
pub fn wbmpc() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_wbmpc"));
    c.current_dir(root());
    c
}

/// Run wbmpc with `args`, assert that it succeeded (showing its output if not), return its stdout.
pub fn wbmpc_ok<S: AsRef<std::ffi::OsStr>>(args: impl IntoIterator<Item = S>) -> String {
    let out = wbmpc().args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// stdout and stderr of a finished command, for assertion messages.
pub fn output_text(out: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// An empty temp folder `wbmpc-SUITE-NAME-PID` (what a previous run left there is removed).
pub fn fresh_dir(suite: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wbmpc-{suite}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `wbmpc ARGS --out DIR` whether it succeeds or not: its metrics.json (a missing one panics with the
/// output) and its output, for assertion messages.
pub fn metrics_of(args: &[&str], dir: &Path) -> (serde_json::Value, String) {
    let out = wbmpc().args(args).arg("--out").arg(dir).output().unwrap();
    let text = output_text(&out);
    let m = std::fs::read_to_string(dir.join("metrics.json"))
        .unwrap_or_else(|e| panic!("no metrics.json ({e}): {text}"));
    (serde_json::from_str(&m).unwrap(), text)
}

/// `wbmpc run ARGS --out DIR`, asserted to succeed; its metrics.json and its output.
pub fn run_metrics<S: AsRef<std::ffi::OsStr>>(
    args: impl IntoIterator<Item = S>,
    dir: &Path,
) -> (serde_json::Value, String) {
    let out = wbmpc()
        .arg("run")
        .args(args)
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap();
    let text = output_text(&out);
    assert!(out.status.success(), "{text}");
    let m =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    (m, text)
}

/// A copy of the shipped robot file `robot` in a temp folder `tag`, its URDF path made absolute and `edit` applied.
pub fn edited_robot(robot: &str, tag: &str, edit: impl FnOnce(String) -> String) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("wbmpc-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let robots = root().join("sim/robots");
    let text = std::fs::read_to_string(robots.join(format!("{robot}.toml"))).unwrap();
    let urdf_line = text.lines().find(|l| l.starts_with("urdf = ")).unwrap();
    let urdf = urdf_line.trim_start_matches("urdf = ").trim_matches('"');
    let text = text.replace(
        urdf_line,
        &format!("urdf = \"{}\"", robots.join(urdf).display()),
    );
    let file = dir.join(format!("{tag}.toml"));
    std::fs::write(&file, edit(text)).unwrap();
    file
}
