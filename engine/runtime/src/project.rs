//! `Project`: the folder a host loads robots, worlds and behaviour libraries from (the one that holds
//! `sim/robots`, `sim/worlds` and `stdlib/`), and compiling a behaviour file against a robot and world.
use std::path::{Path, PathBuf};
use std::sync::Arc;
use wbmpc_behaviour::{BehaviourEngine, Plan, RobotInfo, ScriptContext};
use wbmpc_core::model::RobotModel;
use wbmpc_core::world::World;

/// Why a project, robot, world or behaviour could not be loaded (one line, naming the file).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProjectError {
    #[error("{0}")]
    NotFound(String),
    #[error(transparent)]
    Robot(#[from] wbmpc_core::model::ModelError),
    #[error(transparent)]
    World(#[from] wbmpc_core::world::WorldError),
    #[error("{0}")]
    Behaviour(String),
}

/// The wbmpc project folder.
#[derive(Clone, Debug, PartialEq)]
pub struct Project {
    root: PathBuf,
}

impl Project {
    /// `WBMPC_HOME`, else the current directory or one of its parents, else a folder above the
    /// executable: the first that holds `sim/robots` and `stdlib/`.
    pub fn find() -> Result<Project, ProjectError> {
        if let Ok(home) = std::env::var("WBMPC_HOME") {
            return Project::at(home);
        }
        let starts = [std::env::current_dir().ok(), std::env::current_exe().ok()];
        for start in starts.iter().flatten() {
            if let Some(dir) = start.ancestors().find(|d| is_root(d)) {
                return Ok(Project {
                    root: dir.to_path_buf(),
                });
            }
        }
        Err(ProjectError::NotFound(
            "cannot find the wbmpc project folder (with sim/robots and stdlib/): run from inside it or set WBMPC_HOME".into(),
        ))
    }

    /// The project at `root` (refused unless it holds `sim/robots` and `stdlib/`).
    pub fn at(root: impl Into<PathBuf>) -> Result<Project, ProjectError> {
        let root = root.into();
        if !is_root(&root) {
            return Err(ProjectError::NotFound(format!(
                "{} does not contain sim/robots and stdlib/",
                root.display()
            )));
        }
        Ok(Project { root })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn robots_dir(&self) -> PathBuf {
        self.root.join("sim/robots")
    }
    pub fn worlds_dir(&self) -> PathBuf {
        self.root.join("sim/worlds")
    }

    /// A robot by name (`sim/robots/NAME.toml`) or robot-file path.
    pub fn robot(&self, name_or_path: &str) -> Result<Arc<RobotModel>, ProjectError> {
        Ok(Arc::new(RobotModel::resolve(
            name_or_path,
            &self.robots_dir(),
        )?))
    }

    /// A world by name (`sim/worlds/NAME.toml`) or world-file path.
    pub fn world(&self, name_or_path: &str) -> Result<World, ProjectError> {
        let p = Path::new(name_or_path);
        let path = if p.extension().is_some_and(|e| e == "toml") || p.components().count() > 1 {
            p.to_path_buf()
        } else {
            self.worlds_dir().join(format!("{name_or_path}.toml"))
        };
        if !path.exists() {
            return Err(ProjectError::NotFound(format!(
                "no world '{name_or_path}' ({} does not exist; worlds are in {})",
                path.display(),
                self.worlds_dir().display()
            )));
        }
        Ok(World::load(&path)?)
    }

    /// What scripts see of `model` in `world`: libraries from the behaviour's own folder, then
    /// `extra` folders, then WBMPC_BEHAVIOUR_PATH, then the project's stdlib/.
    pub fn script_context(
        &self,
        model: &RobotModel,
        world: &World,
        extra: &[PathBuf],
    ) -> ScriptContext {
        let mut search: Vec<PathBuf> = extra.to_vec();
        search.extend(ScriptContext::default_search_path(Some(
            self.root.join("stdlib"),
        )));
        ScriptContext::new(
            RobotInfo::from_model(model),
            Arc::new(world.clone()),
            search,
        )
    }

    /// Compile the behaviour `file` (relative paths from the project folder when they do not exist
    /// from the current directory) for `model` in `world`.
    pub fn compile(
        &self,
        file: impl AsRef<Path>,
        model: &RobotModel,
        world: &World,
    ) -> Result<Plan, ProjectError> {
        let file = file.as_ref();
        let file = if file.exists() || file.is_absolute() {
            file.to_path_buf()
        } else {
            self.root.join(file)
        };
        BehaviourEngine::new(self.script_context(model, world, &[]))
            .compile_file(&file)
            .map_err(|e| ProjectError::Behaviour(e.to_string()))
    }
}

/// A folder with `sim/robots` and `stdlib/` (a stray copy of `sim/` alone, e.g. in /tmp, is not one:
/// behaviours run from there would lose the stdlib).
fn is_root(p: &Path) -> bool {
    p.join("sim/robots").is_dir() && p.join("stdlib").is_dir()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_with_sim_robots_but_no_stdlib_is_not_the_project() {
        let d = std::env::temp_dir().join(format!("wbmpc-root-{}", std::process::id()));
        std::fs::create_dir_all(d.join("sim/robots")).unwrap();
        assert!(!is_root(&d));
        assert!(Project::at(&d).unwrap_err().to_string().contains("stdlib"));
        std::fs::create_dir_all(d.join("stdlib")).unwrap();
        assert!(is_root(&d));
        assert_eq!(Project::at(&d).unwrap().root(), d);
        let _ = std::fs::remove_dir_all(&d);
    }
}
