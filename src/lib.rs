//! sead: real-time force control of a Series Elastic Actuator.
//!
//! See ARCHITECTURE.md for the code map and the invariants.

pub mod bus;
pub mod control;
pub mod daemon;
pub mod experiments;
pub mod plant;
pub mod sim;
