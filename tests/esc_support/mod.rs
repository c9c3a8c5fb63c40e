//! Shared by the `esc_*` tests: the demo SubDevice's configuration, and an in-process "wire" that feeds
//! ethercrab's PDU loop (`PduTx::next_sendable_frame` → `send_blocking` → `PduRx::receive_frame`)
//! through the emulated ESC, with no network and no root. ethercrab's async calls run under
//! `futures_lite::future::block_on`, raced against a pump future that the PDU loop wakes.

#![allow(dead_code)]

use sead::sim::ethercat::demo::DemoDrive;
use sead::sim::ethercat::{Esc, EscConfig, Identity, SiiConfig, SmLayout};

pub const IDENTITY: Identity = Identity {
    vendor_id: 0x0000_0A5E,
    product_code: 0x5EA0_0001,
    revision: 0x0001_0000,
    serial: 0x0000_2A2A,
};
/// The General category's name string (SOEM's name, ethercrab's `description()`).
pub const NAME: &str = "SEA drive (sim)";
/// The order number string: what ethercrab reports as `name()` (as "EL2889" for a Beckhoff terminal).
pub const ORDER: &str = "SEAD-ESC-1";

pub fn config() -> EscConfig {
    EscConfig {
        sii: SiiConfig {
            identity: IDENTITY,
            alias: 0x0000,
            name: NAME.to_string(),
            order: ORDER.to_string(),
            sm: SmLayout::default(),
            size_bytes: 2048,
        },
        ram_kib: 8,
        sii_read_8: true,
        sii_busy_ns: 0,
        dc: true,
        local_clock_offset_ns: 123_456_789,
    }
}

pub fn esc() -> Esc<DemoDrive> {
    Esc::new(&config(), DemoDrive::new(IDENTITY, NAME)).expect("valid ESC config")
}

pub use wire::*;

mod wire {
    use super::*;
    use ethercrab::{PduRx, PduTx};
    use futures_lite::future::{block_on, or};
    use std::cell::{Cell, RefCell};
    use std::future::{Future, poll_fn};
    use std::task::Poll;
    use std::time::Instant;

    /// The ESC's time base: wall time since the start of the test plus what the test skipped ahead.
    pub struct Clock {
        start: Instant,
        skip: Cell<u64>,
    }

    impl Clock {
        pub fn new() -> Self {
            Self {
                start: Instant::now(),
                skip: Cell::new(0),
            }
        }
        pub fn now(&self) -> u64 {
            self.start.elapsed().as_nanos() as u64 + self.skip.get()
        }
        pub fn skip(&self, ns: u64) {
            self.skip.set(self.skip.get() + ns);
        }
    }

    /// ethercrab's side of the PDU loop wired to the ESC.
    pub struct Wire {
        pub esc: Esc<DemoDrive>,
        tx: PduTx<'static>,
        rx: PduRx<'static>,
        buf: Vec<u8>,
        pub frames: u64,
        pub lost: u64,
    }

    impl Wire {
        pub fn new(esc: Esc<DemoDrive>, tx: PduTx<'static>, rx: PduRx<'static>) -> RefCell<Self> {
            RefCell::new(Self {
                esc,
                tx,
                rx,
                buf: vec![0; 2048],
                frames: 0,
                lost: 0,
            })
        }

        fn pump(&mut self, now: u64) {
            while let Some(frame) = self.tx.next_sendable_frame() {
                let buf = &mut self.buf;
                let mut len = 0;
                frame
                    .send_blocking(|bytes| {
                        buf[..bytes.len()].copy_from_slice(bytes);
                        len = bytes.len();
                        Ok(len)
                    })
                    .expect("send into the wire");
                self.frames += 1;
                match self.esc.process_frame(&mut self.buf[..len], now) {
                    Ok(n) => {
                        self.rx
                            .receive_frame(&self.buf[..n])
                            .expect("ethercrab takes the reply");
                    }
                    Err(_) => self.lost += 1,
                }
            }
        }
    }

    /// Run one of ethercrab's futures to completion with the ESC answering its frames.
    pub fn run<F: Future>(wire: &RefCell<Wire>, clock: &Clock, fut: F) -> F::Output {
        let pump = poll_fn(|cx| {
            let mut w = wire.borrow_mut();
            w.tx.replace_waker(cx.waker());
            w.pump(clock.now());
            Poll::Pending
        });
        block_on(or(fut, pump))
    }
}
