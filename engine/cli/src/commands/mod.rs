//! One module per `wbmpc` subcommand.
pub mod bench;
pub mod check;
pub mod model;
pub mod qp;
pub mod plot;
pub mod replay;
pub mod run;
