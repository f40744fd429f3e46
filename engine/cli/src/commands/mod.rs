//! One module per `wbmpc` subcommand.
pub mod bench;
pub mod model;
pub mod run;
