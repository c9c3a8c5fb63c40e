//! A simulated EtherCAT SubDevice at the register level: an emulated EtherCAT Slave Controller (ESC)
//! with the SII EEPROM, FMMUs, SyncManagers, the AL state machine, a CoE mailbox, distributed clocks
//! and the process-data watchdog, so that a standard MainDevice (ethercrab, SOEM) can scan it, read its
//! EEPROM, configure it, take it to OP, exchange SDOs and process data with correct working counters.
//!
//! What runs where:
//! - [`Esc`] (`esc.rs`) is sans-IO: `process_frame(&mut frame, now_ns)` rewrites one Ethernet frame in
//!   place and says whether to send it back; `poll(now_ns)` runs the timers (SM watchdog, SYNC0, SII
//!   busy). No clock, no socket, no allocation after `new`. In-process tests feed it from ethercrab's
//!   `PduTx`/`PduRx`; `sea-sim ethercat` puts it on an AF_PACKET socket.
//! - Behind the ESC's PDI sits an [`EscApplication`]: the object dictionary (SDO), the process data
//!   (outputs in, inputs out), AL state changes, watchdog expiry and SYNC0. [`sim_drive::SimDrive`] puts
//!   the CAN face's simulated drive + sensor board + plant there; [`demo::DemoDrive`] is a small stand-in
//!   with the same CiA 402 torque mapping.
//! - [`line::Line`] chains several ESCs on one wire (a segment of N SubDevices: `sea-sim ethercat --axes`).
//! - `sii.rs` builds the EEPROM image, `al.rs` holds the state-machine rules and AL status codes,
//!   `mailbox.rs` the mailbox header and the CoE SDO server, `regs.rs` the register map.

pub mod al;
pub mod demo;
pub mod esc;
pub mod line;
pub mod mailbox;
pub mod regs;
pub mod sii;
pub mod sim_drive;

pub use al::{AlState, AlStatusCode};
pub use esc::{Esc, EscConfig, EscError, EscFaults, EscStats, FrameError};
pub use line::Line;
pub use sii::{Identity, SiiConfig, SmLayout};

use crate::io::canopen::sdo::SdoAbort;

/// The application behind the ESC's process data interface. Called from inside
/// [`Esc::process_frame`] / [`Esc::poll`]; it must not block or allocate.
pub trait EscApplication {
    /// Read object `index:sub` into `buf`; returns the value's length in bytes.
    fn sdo_read(&mut self, index: u16, sub: u8, buf: &mut [u8]) -> Result<usize, SdoAbort>;
    /// Write object `index:sub`.
    fn sdo_write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort>;
    /// Bytes of the RxPDOs assigned to SM2 (MainDevice → SubDevice) under the current assignment.
    fn output_len(&self) -> usize;
    /// Bytes of the TxPDOs assigned to SM3 (SubDevice → MainDevice).
    fn input_len(&self) -> usize;
    /// A complete SM2 buffer arrived in OP.
    fn outputs(&mut self, pdo: &[u8], now_ns: u64);
    /// Fill the SM3 buffer (called before each frame in SAFE-OP and OP unless inputs are frozen).
    fn inputs(&mut self, pdo: &mut [u8], now_ns: u64);
    /// The ESC is about to go `from → to`; an `Err` refuses an upward transition with that AL status code.
    fn al_state_change(&mut self, from: AlState, to: AlState) -> Result<(), AlStatusCode> {
        let _ = (from, to);
        Ok(())
    }
    /// The process-data watchdog expired: drive the outputs to their safe values.
    fn watchdog_expired(&mut self, now_ns: u64);
    /// A SYNC0 pulse (DC synchronous mode).
    fn sync0(&mut self, now_ns: u64) {
        let _ = now_ns;
    }
    /// The drive's torque actual (per mille of the rated torque), for the runner's log; `None` without a
    /// drive.
    fn torque_actual(&self) -> Option<i16> {
        None
    }
}
