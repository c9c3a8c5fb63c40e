//! The simulated SEA on the bus: an emulated CiA 402 drive and sensor board backed by the physical plant.

pub mod drive402;
pub mod faults;
pub mod od;
