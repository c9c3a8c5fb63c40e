//! Tests that need a live vcan0 (created by scripts/vcan-tests.sh, on the host or in the guest kernel).
//! Run one at a time: they share the interface.

mod axes;
mod binaries;
mod buses;
mod can;
mod daemon;

mod master;

mod sim_safety;
mod smoke;
