//! One module per `wbmpc` subcommand.
pub mod model;
