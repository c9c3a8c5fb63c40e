//! The daemon: configuration, the safety supervisor, the real-time loop and its non-real-time side.

pub mod app;
pub mod channels;
pub mod config;
pub mod cycle;
pub mod histogram;
pub mod limiter;
pub mod notify;
pub mod protocol;
pub mod recorder;
pub mod rt;
pub mod runner;
pub mod server;
pub mod simulated;
pub mod supervisor;
