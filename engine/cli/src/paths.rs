//! Where the project's data lives, for the CLI: the runtime's `Project` (the folder that holds `sim/`,
//! `stdlib/` and `behaviours/`), with its errors as anyhow's.
use anyhow::Result;
use std::path::PathBuf;
use wbmpc_runtime::Project;

/// The project folder (`Project::find`).
pub fn project() -> Result<Project> {
    Ok(Project::find()?)
}

pub fn project_root() -> Result<PathBuf> {
    Ok(project()?.root().to_path_buf())
}
