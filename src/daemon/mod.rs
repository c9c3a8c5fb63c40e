//! The daemon: configuration, the safety supervisor, the real-time loop and its non-real-time side.

pub mod config;
pub mod histogram;
pub mod limiter;
pub mod protocol;
pub mod rt;
pub mod supervisor;
