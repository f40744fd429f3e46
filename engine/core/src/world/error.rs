//! `WorldError`: why a world file could not be used, naming the file and, when known, the field.
use std::path::PathBuf;

/// Why a world file could not be used. The message names the file and, when known, the field.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    #[error("failed to read world file '{path}': {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("world file '{path}' is not valid: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("world file '{path}': field '{field}' {message}")]
    Invalid {
        path: PathBuf,
        field: String,
        message: String,
    },
}
