//! Integration tests of wbmpc: one binary, one module per concern.
mod behaviour_language;
mod behaviour_reload;
mod collision;
mod common;
mod controller;
mod door;
mod experiments;
mod faults;
mod fk_pybullet;
mod ik_wbc;
mod model_cli;
mod pybullet_run;
mod record;
mod ros2;
mod session;
mod sweep;
