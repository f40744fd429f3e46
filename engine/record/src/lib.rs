//! wbmpc-record: what a run leaves behind for people to look at. `recorder` writes an MCAP file (Foxglove
//! schemas as protobuf where one exists, wbmpc's own channels as JSON; `schema` lists them) from a logging
//! thread that the control loop feeds through a bounded channel without ever blocking, and serves the same
//! channels live (`live`, `wbmpc run --live`); `frames`, `scene` and `robot_description` make the 3-D
//! content (transforms, the world and the plan, the URDF); `reader` reads a recording back into `RunData`;
//! `plot` renders the standard figures from `RunData` (in memory or read back); `figures` draws several runs
//! in one figure; `video` turns camera frames into a GIF.
pub mod convert;
pub mod data;
pub mod figures;
pub mod frames;
pub mod live;
pub mod plot;
pub mod reader;
pub mod recorder;
pub mod robot_description;
pub mod scene;
pub mod scene_figure;
pub mod schema;
pub mod video;

pub use data::{RunData, RunInfo, StageSpan};
pub use plot::{plot_run, PlotFormat};
pub use reader::{read_mcap, Recording};
pub use recorder::{ImageSink, RecordStats, Recorder, RecorderOptions};
pub use wbmpc_runtime::TickRecord;

use std::path::PathBuf;

/// Why a recording, a read-back, a figure or a video could not be made. Each names the file concerned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("cannot read recording {path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("recording {path} has no ticks (no /robot/joint_states messages)")]
    Empty { path: PathBuf },
    #[error("cannot draw {path}: {message}")]
    Plot { path: PathBuf, message: String },
    #[error("recording {path} is of format {found}, newer than this wbmpc reads (formats 1 to {supported}): use a newer wbmpc")]
    NewerFormat {
        path: PathBuf,
        found: u64,
        supported: u64,
    },
    #[error("cannot serve the live view on 127.0.0.1:{port}: {message}")]
    Live { port: u16, message: String },
    #[error("recorder thread failed: {0}")]
    Thread(String),
}
