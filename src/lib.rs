//! sead: real-time force control of a Series Elastic Actuator.
//!
//! See ARCHITECTURE.md for the code map and the invariants.

pub mod control;
pub mod counting_alloc;
pub mod experiments;
pub mod fixed;
pub mod io;
pub mod os;
pub mod plant;
pub mod rt;
pub mod service;
pub mod sim;
