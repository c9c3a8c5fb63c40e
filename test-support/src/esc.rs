//! Shared by the `esc_*` tests: the demo SubDevice's configuration, and an in-process "wire" that feeds
//! ethercrab's PDU loop (`PduTx::next_sendable_frame` → `send_blocking` → `PduRx::receive_frame`)
//! through the emulated ESC, with no network and no root. ethercrab's async calls run under
//! `futures_lite::future::block_on`, raced against a pump future that the PDU loop wakes.

use sead::sim::ethercat::demo::DemoDrive;
pub use sead::sim::ethercat::demo::{IDENTITY, NAME, ORDER};
use sead::sim::ethercat::{Esc, EscConfig};

pub fn config() -> EscConfig {
    sead::sim::ethercat::demo::esc_config()
}

pub fn esc() -> Esc<DemoDrive> {
    Esc::new(&config(), DemoDrive::new(IDENTITY, NAME)).expect("valid ESC config")
}

pub use wire::*;

mod wire {
    use super::*;
    use ethercrab::{PduRx, PduTx};
    use futures_lite::future::{block_on, or};
    use sead::sim::ethercat::{EscApplication, FrameError, Line};
    use std::cell::{Cell, RefCell};
    use std::future::{Future, poll_fn};
    use std::task::Poll;
    use std::time::Instant;

    /// The ESC's time base: wall time since the start of the test plus what the test skipped ahead.
    pub struct Clock {
        start: Instant,
        skip: Cell<u64>,
    }

    impl Default for Clock {
        fn default() -> Self {
            Self::new()
        }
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

    /// What answers on the wire: one ESC or a line of them.
    pub trait Segment {
        fn answer(&mut self, frame: &mut [u8], now: u64) -> Result<usize, FrameError>;
    }

    impl<A: EscApplication> Segment for Esc<A> {
        fn answer(&mut self, frame: &mut [u8], now: u64) -> Result<usize, FrameError> {
            self.process_frame(frame, now)
        }
    }

    impl<A: EscApplication> Segment for Line<A> {
        fn answer(&mut self, frame: &mut [u8], now: u64) -> Result<usize, FrameError> {
            self.process_frame(frame, now)
        }
    }

    /// ethercrab's side of the PDU loop wired to the ESC (or the line).
    pub struct Wire<S = Esc<DemoDrive>> {
        pub esc: S,
        tx: PduTx<'static>,
        rx: PduRx<'static>,
        buf: Vec<u8>,
        pub frames: u64,
        pub lost: u64,
        /// Bytes of the latest frame ethercrab sent.
        pub last_len: usize,
    }

    impl<S: Segment> Wire<S> {
        pub fn new(esc: S, tx: PduTx<'static>, rx: PduRx<'static>) -> RefCell<Self> {
            RefCell::new(Self {
                esc,
                tx,
                rx,
                buf: vec![0; 2048],
                frames: 0,
                lost: 0,
                last_len: 0,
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
                self.last_len = len;
                match self.esc.answer(&mut self.buf[..len], now) {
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
    pub fn run<S: Segment, F: Future>(wire: &RefCell<Wire<S>>, clock: &Clock, fut: F) -> F::Output {
        let pump = poll_fn(|cx| {
            let mut w = wire.borrow_mut();
            w.tx.replace_waker(cx.waker());
            w.pump(clock.now());
            Poll::Pending
        });
        block_on(or(fut, pump))
    }
}

/// A hand-built EtherCAT frame: Ethernet header from `src_mac`, then the datagrams, "more" bits set.
pub fn frame(src_mac: [u8; 6], datagrams: &[(u8, u32, &[u8])]) -> Vec<u8> {
    let mut f = vec![0xFF; 6];
    f.extend_from_slice(&src_mac);
    f.extend_from_slice(&0x88A4u16.to_be_bytes());
    let body: usize = datagrams.iter().map(|(_, _, d)| 12 + d.len()).sum();
    f.extend_from_slice(&((body as u16) | 0x1000).to_le_bytes());
    for (i, (cmd, addr, data)) in datagrams.iter().enumerate() {
        f.push(*cmd);
        f.push(i as u8);
        f.extend_from_slice(&addr.to_le_bytes());
        let more = if i + 1 < datagrams.len() { 0x8000 } else { 0 };
        f.extend_from_slice(&((data.len() as u16) | more).to_le_bytes());
        f.extend_from_slice(&0u16.to_le_bytes());
        f.extend_from_slice(data);
        f.extend_from_slice(&0u16.to_le_bytes());
    }
    while f.len() < 60 {
        f.push(0);
    }
    f
}

/// One returned datagram: address field (ADP|ADO or logical), data, working counter.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Returned {
    pub addr: u32,
    pub data: Vec<u8>,
    pub wkc: u16,
}

impl Returned {
    pub fn adp(&self) -> u16 {
        self.addr as u16
    }
    pub fn u16(&self) -> u16 {
        u16::from_le_bytes([self.data[0], self.data[1]])
    }
}

/// The datagrams of a frame the ESC sent back.
pub fn parse(f: &[u8]) -> Vec<Returned> {
    let len = usize::from(u16::from_le_bytes([f[14], f[15]]) & 0x7FF);
    let mut pos = 16;
    let end = 16 + len;
    let mut out = Vec::new();
    while pos + 12 <= end {
        let addr = u32::from_le_bytes(f[pos + 2..pos + 6].try_into().expect("4 bytes"));
        let lw = u16::from_le_bytes([f[pos + 6], f[pos + 7]]);
        let n = usize::from(lw & 0x7FF);
        let data = f[pos + 10..pos + 10 + n].to_vec();
        let wkc = u16::from_le_bytes([f[pos + 10 + n], f[pos + 11 + n]]);
        out.push(Returned { addr, data, wkc });
        pos += 12 + n;
        if lw & 0x8000 == 0 {
            break;
        }
    }
    out
}

/// Physical address field of a configured-address or auto-increment datagram.
pub fn phys(adp: u16, ado: u16) -> u32 {
    u32::from(adp) | (u32::from(ado) << 16)
}

pub const ETHERCRAB_MAC: [u8; 6] = [0x10; 6];
pub const SOEM_MAC: [u8; 6] = [0x01; 6];

/// Send one frame through `esc` at `now`, return its datagrams.
pub fn exchange<A: sead::sim::ethercat::EscApplication>(
    esc: &mut Esc<A>,
    now: u64,
    datagrams: &[(u8, u32, &[u8])],
) -> Vec<Returned> {
    let mut f = frame(ETHERCRAB_MAC, datagrams);
    let n = esc.process_frame(&mut f, now).expect("the ESC answers");
    parse(&f[..n])
}

use sead::sim::ethercat::esc::cmd::{APWR, FPRD, FPWR};

/// The station address the tests configure.
pub const ST: u16 = 0x1000;

pub fn sm(start: u16, len: u16, ctl: u8, enable: bool) -> [u8; 8] {
    let [s0, s1] = start.to_le_bytes();
    let [l0, l1] = len.to_le_bytes();
    [s0, s1, l0, l1, ctl, 0, u8::from(enable), 0]
}

pub fn fmmu(logical: u32, len: u16, physical: u16, ty: u8) -> [u8; 16] {
    let mut f = [0u8; 16];
    f[0..4].copy_from_slice(&logical.to_le_bytes());
    f[4..6].copy_from_slice(&len.to_le_bytes());
    f[7] = 7;
    f[8..10].copy_from_slice(&physical.to_le_bytes());
    f[11] = ty;
    f[12] = 1;
    f
}

pub fn one<A: sead::sim::ethercat::EscApplication>(
    esc: &mut Esc<A>,
    c: u8,
    addr: u32,
    data: &[u8],
) -> Returned {
    exchange(esc, 0, &[(c, addr, data)]).remove(0)
}

pub fn al<A: sead::sim::ethercat::EscApplication>(esc: &mut Esc<A>, request: u16) -> (u16, u16) {
    one(esc, FPWR, phys(ST, 0x0120), &request.to_le_bytes());
    let s = one(esc, FPRD, phys(ST, 0x0130), &[0; 2]).u16();
    let c = one(esc, FPRD, phys(ST, 0x0134), &[0; 2]).u16();
    (s, c)
}

pub fn to_pre_op<A: sead::sim::ethercat::EscApplication>(esc: &mut Esc<A>) {
    one(esc, APWR, phys(0, 0x0010), &ST.to_le_bytes());
    one(esc, FPWR, phys(ST, 0x0800), &sm(0x1000, 128, 0x26, true));
    one(esc, FPWR, phys(ST, 0x0808), &sm(0x1080, 128, 0x22, true));
    assert_eq!(al(esc, 0x02), (0x02, 0));
}

pub fn to_op<A: sead::sim::ethercat::EscApplication>(esc: &mut Esc<A>) {
    to_pre_op(esc);
    one(esc, FPWR, phys(ST, 0x0810), &sm(0x1100, 4, 0x64, true));
    one(esc, FPWR, phys(ST, 0x0818), &sm(0x1180, 17, 0x20, true));
    one(esc, FPWR, phys(ST, 0x0600), &fmmu(0, 4, 0x1100, 0x02));
    one(esc, FPWR, phys(ST, 0x0610), &fmmu(4, 17, 0x1180, 0x01));
    assert_eq!(al(esc, 0x04), (0x04, 0));
    assert_eq!(al(esc, 0x08), (0x08, 0));
}

/// Timeouts for a MainDevice on a loaded 2-core machine: ethercrab runs them on the wall clock, which can
/// stall a test thread for tens of ms (an EEPROM read once timed out at the 10 ms default). PDU `pdu`,
/// EEPROM 1 s, the rest ethercrab's defaults.
pub fn timeouts(pdu: std::time::Duration) -> ethercrab::Timeouts {
    ethercrab::Timeouts {
        pdu,
        eeprom: std::time::Duration::from_secs(1),
        ..ethercrab::Timeouts::default()
    }
}

/// ethercrab's MainDevice on `pdu_loop` with `timeouts` and `dc_iterations` static DC sync iterations
/// (ethercrab's default is 10 000: tests want fewer).
pub fn main_device<'sto>(
    pdu_loop: ethercrab::PduLoop<'sto>,
    timeouts: ethercrab::Timeouts,
    dc_iterations: u32,
) -> ethercrab::MainDevice<'sto> {
    ethercrab::MainDevice::new(
        pdu_loop,
        timeouts,
        ethercrab::MainDeviceConfig {
            dc_static_sync_iterations: dc_iterations,
            ..ethercrab::MainDeviceConfig::default()
        },
    )
}
