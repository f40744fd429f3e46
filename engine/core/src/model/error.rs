//! Errors of robot loading: each names the file and the joint, link or key it concerns.
use std::path::PathBuf;

/// A robot file or URDF that cannot be used. Displays as one line, e.g.
/// `failed to load robot 'sim/robots/x.urdf': joint 'j4' has lower limit 2 > upper limit 1`.
#[derive(Debug, thiserror::Error)]
#[error("failed to load robot '{}': {what}", file.display())]
pub struct ModelError {
    pub file: PathBuf,
    pub what: String,
}

impl ModelError {
    pub(crate) fn new(file: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        ModelError {
            file: file.into(),
            what: what.into(),
        }
    }
}
