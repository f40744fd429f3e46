//! `ScriptError`: every way a behaviour can fail to compile, check or reload, displayed as
//! `file:line:col: message (context)` so editors and CI can jump to the line.
use std::fmt;
use std::path::{Path, PathBuf};

/// What went wrong, broadly (the message says exactly what).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ScriptErrorKind {
    /// the file could not be read
    Io,
    /// the script does not parse
    Syntax,
    /// an import could not be resolved, escapes the search path or is incompatible
    Import,
    /// the script raised an error while running (bad argument, unknown key, unknown frame...)
    Runtime,
    /// the script hit its operation / wall-clock / size budget
    Budget,
    /// the behaviour ran but what it declared is not a valid plan (timeline, weights, reach...)
    Validation,
    /// a new plan cannot replace the running one (different task set)
    Swap,
}

/// A script position: 1-based line and column (0 = unknown).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Origin {
    pub file: PathBuf,
    pub line: usize,
    pub col: usize,
}

impl Origin {
    pub fn new(file: impl Into<PathBuf>, line: usize, col: usize) -> Self {
        Origin {
            file: file.into(),
            line,
            col,
        }
    }
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.file.display())
        } else {
            write!(f, "{}:{}:{}", self.file.display(), self.line, self.col)
        }
    }
}

/// An error in a behaviour script, with where it happened and what it concerns.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub struct ScriptError {
    pub kind: ScriptErrorKind,
    pub origin: Origin,
    pub message: String,
    /// outer context, innermost first: "in function 'reach' called at a.rhai:3:5", "stage 'grasp'"
    pub context: Vec<String>,
}

impl ScriptError {
    pub fn new(kind: ScriptErrorKind, origin: Origin, message: impl Into<String>) -> Self {
        ScriptError {
            kind,
            origin,
            message: message.into(),
            context: Vec::new(),
        }
    }
    pub fn io(file: &Path, err: &std::io::Error) -> Self {
        ScriptError::new(
            ScriptErrorKind::Io,
            Origin::new(file, 0, 0),
            format!("cannot read: {err}"),
        )
    }
    pub fn with_context(mut self, context: impl Into<String>) -> Self {
        self.context.push(context.into());
        self
    }
    /// The line (1-based), if known.
    pub fn line(&self) -> Option<usize> {
        (self.origin.line > 0).then_some(self.origin.line)
    }
}

impl fmt::Display for ScriptError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.origin, self.message)?;
        if !self.context.is_empty() {
            write!(f, " ({})", self.context.join("; "))?;
        }
        Ok(())
    }
}
