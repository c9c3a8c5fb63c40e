//! The simulated SEA on the bus: an emulated CiA 402 drive and sensor board backed by the physical plant.
//!
//! `SimNode` is the sans-IO core (frames in, frames out, time passed in); `SimBus` runs it in-process as a
//! `Bus` (the daemon's embedded default); `sea-sim run` puts the same node on a SocketCAN interface.

pub mod bus;
pub mod config;
pub mod consumer;
pub mod drive402;
pub mod ethercat;
pub mod faults;
pub mod node;
pub mod od;

pub use bus::SimBus;
pub use node::{SimError, SimNode, SimOutput, SimParams, SimStats, Timing};
