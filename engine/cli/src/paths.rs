//! Where the project's data lives: the folder that holds `sim/` (robots, worlds, the Python server),
//! `stdlib/` and `behaviours/`. Found from `WBMPC_HOME`, else the current directory and its parents,
//! else the folders above the executable.
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use wbmpc_behaviour::{RobotInfo, ScriptContext};
use wbmpc_core::model::RobotModel;
use wbmpc_core::world::World;

pub fn project_root() -> Result<PathBuf> {
    if let Ok(home) = std::env::var("WBMPC_HOME") {
        let p = PathBuf::from(home);
        if is_root(&p) {
            return Ok(p);
        }
        bail!(
            "WBMPC_HOME={} does not contain sim/robots and stdlib/",
            p.display()
        );
    }
    let mut starts = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        starts.push(cwd);
    }
    if let Ok(exe) = std::env::current_exe() {
        starts.push(exe);
    }
    for start in starts {
        for dir in start.ancestors() {
            if is_root(dir) {
                return Ok(dir.to_path_buf());
            }
        }
    }
    bail!("cannot find the wbmpc project folder (with sim/robots and stdlib/): run from inside it or set WBMPC_HOME")
}

/// A folder with `sim/robots` and `stdlib/` (a stray copy of `sim/` alone, e.g. in /tmp, is not one:
/// behaviours run from there would lose the stdlib).
fn is_root(p: &Path) -> bool {
    p.join("sim/robots").is_dir() && p.join("stdlib").is_dir()
}

pub fn robots_dir(root: &Path) -> PathBuf {
    root.join("sim/robots")
}

pub fn worlds_dir(root: &Path) -> PathBuf {
    root.join("sim/worlds")
}

#[cfg(test)]
mod tests {
    use super::is_root;

    #[test]
    fn a_folder_with_sim_robots_but_no_stdlib_is_not_the_project() {
        let d = std::env::temp_dir().join(format!("wbmpc-root-{}", std::process::id()));
        std::fs::create_dir_all(d.join("sim/robots")).unwrap();
        assert!(!is_root(&d));
        std::fs::create_dir_all(d.join("stdlib")).unwrap();
        assert!(is_root(&d));
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// Script context for `model` in `world`: libraries from the behaviour's folder (added by the engine),
/// `extra` folders (CLI flags), WBMPC_BEHAVIOUR_PATH, then the project's stdlib/.
pub fn script_context(
    model: &RobotModel,
    world: &World,
    extra: &[PathBuf],
    root: &Path,
) -> ScriptContext {
    let mut search: Vec<PathBuf> = extra.to_vec();
    search.extend(ScriptContext::default_search_path(Some(
        root.join("stdlib"),
    )));
    ScriptContext::new(
        RobotInfo::from_model(model),
        Arc::new(world.clone()),
        search,
    )
}
