//! Tests that need a live vcan0 (created by scripts/vcan-tests.sh, on the host or in the guest kernel).
//! Run one at a time: they share the interface.

mod axes;
mod binaries;
mod buses;
mod can;
mod daemon;
mod guest;
mod master;
mod sea_sim;
mod sim_safety;
mod smoke;
