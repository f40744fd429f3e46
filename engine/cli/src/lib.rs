//! The `wbmpc` command line: a thin host of the runtime (`wbmpc-runtime`): subcommands that parse their
//! arguments, build a session, loop it on a simulator and write the run's outputs. The only crate that
//! uses anyhow.
pub mod camera;
pub mod commands;
pub mod exit;
pub mod experiments;
pub mod paths;
pub mod recording;
pub mod sweep;
