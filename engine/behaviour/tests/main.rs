//! Integration tests of wbmpc-behaviour (one binary): error snapshots, sampling around stage
//! switches, the stdlib, the shipped behaviours, imports and hot reload.
mod alloc;
mod api_docs;
mod behaviours;
mod common;
mod errors;
mod imports;
mod language;
mod runner;
mod sampling;
mod stdlib;
mod timing;
mod watch;
