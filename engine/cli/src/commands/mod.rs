//! One module per `wbmpc` subcommand.
pub mod bench;
pub mod check;
pub mod model;
pub mod plot;
pub mod qp;
pub mod replay;
pub mod ros2;
pub mod run;
