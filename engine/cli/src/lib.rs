//! The `wbmpc` command line: subcommands, the control loop that ties plan, solver and simulator
//! together, and the run outputs. The only crate that uses anyhow.
pub mod commands;
pub mod experiments;
pub mod paths;
pub mod qp_choice;
pub mod run;
pub mod stats;
