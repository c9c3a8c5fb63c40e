//! `Esc`: a sans-IO EtherCAT SubDevice Controller. One call processes one Ethernet frame in place, as the
//! ESC's processing unit does while the frame passes: every datagram, working counters, auto-increment
//! addresses, then the reply's source MAC marked locally administered. Time is passed in (ns, any epoch).
//!
//! Registers emulated (ETG.1000.4, ET1100 map): information 0x0000–0x0009, station address/alias,
//! DL status, AL control/status/code, watchdog divider and SM watchdog, SII interface 0x0500–0x050F,
//! 3 FMMUs, 4 SyncManagers (mailbox and buffered mode), DC 0x0900–0x09A7, process RAM from 0x1000.
//! Simplifications: one buffer instead of three per buffered SM, FMMUs byte-aligned (bit offsets
//! ignored), SM registers writable while enabled, an ideal local clock (system time writes record the
//! difference at 0x092C but do not steer the clock), a SYNC0 start time in the past catches up instead
//! of waiting for the 64-bit wrap.
//!
//! Invariant: no clock, no socket, no allocation after `new` (registers, SII image and mailbox buffers
//! are fixed-size, sized at construction).

mod al_control;
mod dc;
mod eeprom;

use super::EscApplication;
use super::al::{AlState, AlStatusCode, check_transition};
use super::mailbox::{CoeServer, MAX_MAILBOX};
use super::regs::*;
use super::sii::{self, SiiConfig, SiiError};

/// EtherType of EtherCAT frames.
pub const ETHERTYPE_ECAT: u16 = 0x88A4;
/// Ethernet header length (no VLAN tag).
pub const ETH_HEADER: usize = 14;
/// Datagram header (10) and working counter (2).
const DG_HEADER: usize = 10;
const DG_WKC: usize = 2;
/// Largest datagram payload (11-bit length field).
pub const MAX_DATAGRAM: usize = 0x7FF;
/// FMMUs and SyncManagers this ESC has.
pub const FMMUS: usize = 3;
pub const SYNC_MANAGERS: usize = 4;

/// EtherCAT command codes (ETG.1000.4 Table 9).
pub mod cmd {
    pub const NOP: u8 = 0;
    pub const APRD: u8 = 1;
    pub const APWR: u8 = 2;
    pub const APRW: u8 = 3;
    pub const FPRD: u8 = 4;
    pub const FPWR: u8 = 5;
    pub const FPRW: u8 = 6;
    pub const BRD: u8 = 7;
    pub const BWR: u8 = 8;
    pub const BRW: u8 = 9;
    pub const LRD: u8 = 10;
    pub const LWR: u8 = 11;
    pub const LRW: u8 = 12;
    pub const ARMW: u8 = 13;
    pub const FRMW: u8 = 14;
}

/// Construction parameters.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EscConfig {
    pub sii: SiiConfig,
    /// Process RAM in KiB (register 0x0006); memory is 4 KiB of registers plus this.
    pub ram_kib: u8,
    /// SII reads return 8 bytes (0x0502 bit 6) instead of 4.
    pub sii_read_8: bool,
    /// How long an SII command keeps the busy bit set (0: done before the next datagram).
    pub sii_busy_ns: u64,
    /// Offer distributed clocks (features bits 2, 3, 8).
    pub dc: bool,
    /// The ESC's local clock at `now_ns = 0` (it powered up at some other time).
    pub local_clock_offset_ns: u64,
}

/// Errors building an [`Esc`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EscError {
    #[error("SII image: {0}")]
    Sii(#[from] SiiError),
    #[error("mailbox size {0} outside 16..={max}", max = MAX_MAILBOX)]
    MailboxSize(u16),
    #[error("SyncManager {sm} area {start:#06x}+{len} is outside the process RAM")]
    SmOutsideRam { sm: usize, start: u16, len: usize },
}

/// Why a frame got no reply.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("frame of {0} bytes is shorter than an Ethernet and EtherCAT header")]
    TooShort(usize),
    #[error("EtherType {0:#06x} is not EtherCAT")]
    NotEtherCat(u16),
    #[error("EtherCAT frame type {0} is not 1 (datagrams)")]
    UnsupportedType(u8),
    #[error("EtherCAT length or datagram at byte {0} runs past the end of the frame")]
    Truncated(usize),
    #[error("frame lost (injected fault)")]
    Lost,
}

/// Faults injectable on the ESC.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EscFaults {
    /// The next `lose_frames` frames get no reply (and are not processed).
    pub lose_frames: u32,
    /// Every frame is lost until cleared (cable pulled).
    pub link_down: bool,
    /// Inputs are not refreshed from the application (the last ones are repeated).
    pub freeze_inputs: bool,
}

/// Counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EscStats {
    pub frames: u64,
    pub lost: u64,
    pub datagrams: u64,
    pub mailbox_requests: u64,
    pub outputs_written: u64,
    pub watchdog_expiries: u64,
    pub sync0_pulses: u64,
    pub sync0_missed: u64,
}

/// A SyncManager's registers, clamped to the memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Sm {
    start: usize,
    len: usize,
    ctl: u8,
    enabled: bool,
}

impl Sm {
    fn mailbox(&self) -> bool {
        self.ctl & SM_CTL_MODE_MASK == SM_CTL_MODE_MAILBOX
    }
    fn ecat_writes(&self) -> bool {
        self.ctl & SM_CTL_DIR_MASK == SM_CTL_DIR_WRITE
    }
    fn end(&self) -> usize {
        self.start + self.len
    }
    fn hits(&self, start: usize, end: usize) -> bool {
        self.enabled && self.len > 0 && start < self.end() && self.start < end
    }
    fn covers_last(&self, start: usize, end: usize) -> bool {
        self.enabled && self.len > 0 && start < self.end() && self.end() <= end
    }
}

fn overlaps(start: usize, end: usize, reg: u16, len: u16) -> bool {
    let r = usize::from(reg);
    start < r + usize::from(len) && r < end
}

/// The emulated ESC with its application behind the PDI.
#[derive(Debug)]
pub struct Esc<A> {
    app: A,
    mem: Box<[u8]>,
    sii: Box<[u8]>,
    layout: sii::SmLayout,
    sii_ctl: u16,
    sii_busy_ns: u64,
    sii_busy_until: Option<u64>,
    local_offset: u64,
    al: AlState,
    al_error: bool,
    al_code: AlStatusCode,
    sm_enabled: [bool; SYNC_MANAGERS],
    mbx: CoeServer,
    mbx_req: Box<[u8; MAX_MAILBOX]>,
    mbx_reply: Box<[u8; MAX_MAILBOX]>,
    mbx_request_pending: bool,
    mbx_reply_len: Option<usize>,
    wd_last: u64,
    wd_expired: bool,
    sync0_next: Option<u64>,
    faults: EscFaults,
    inputs_after_outputs: bool,
    stats: EscStats,
    now: u64,
}

impl<A: EscApplication> Esc<A> {
    pub fn new(cfg: &EscConfig, app: A) -> Result<Self, EscError> {
        let image = sii::build(&cfg.sii)?;
        let layout = cfg.sii.sm;
        let mbx = layout.mbx_size;
        if !(16..=MAX_MAILBOX as u16).contains(&mbx) {
            return Err(EscError::MailboxSize(mbx));
        }
        let mem_len = usize::from(PROCESS_RAM) + usize::from(cfg.ram_kib) * 1024;
        for (sm, start, len) in [
            (0, layout.mbx_out_start, usize::from(mbx)),
            (1, layout.mbx_in_start, usize::from(mbx)),
            (2, layout.pd_out_start, 1),
            (3, layout.pd_in_start, 1),
        ] {
            if start < PROCESS_RAM || usize::from(start) + len > mem_len {
                return Err(EscError::SmOutsideRam { sm, start, len });
            }
        }
        let mut esc = Self {
            app,
            mem: vec![0u8; mem_len].into_boxed_slice(),
            sii: image,
            layout,
            sii_ctl: 0,
            sii_busy_ns: cfg.sii_busy_ns,
            sii_busy_until: None,
            local_offset: cfg.local_clock_offset_ns,
            al: AlState::Init,
            al_error: false,
            al_code: AlStatusCode::NO_ERROR,
            sm_enabled: [false; SYNC_MANAGERS],
            mbx: CoeServer::new(),
            mbx_req: Box::new([0; MAX_MAILBOX]),
            mbx_reply: Box::new([0; MAX_MAILBOX]),
            mbx_request_pending: false,
            mbx_reply_len: None,
            wd_last: 0,
            wd_expired: false,
            sync0_next: None,
            faults: EscFaults::default(),
            inputs_after_outputs: false,
            stats: EscStats::default(),
            now: 0,
        };
        esc.mem[usize::from(TYPE)] = 0x11;
        esc.mem[usize::from(REVISION)] = 0x02;
        esc.put16(BUILD, 0x0001);
        esc.mem[usize::from(FMMU_COUNT)] = FMMUS as u8;
        esc.mem[usize::from(SM_COUNT)] = SYNC_MANAGERS as u8;
        esc.mem[usize::from(RAM_SIZE)] = cfg.ram_kib;
        esc.mem[usize::from(PORT_DESC)] = 0x0F; // ports 0 and 1 MII, 2 and 3 not implemented
        // FMMU bit operations, reserved registers; DC, 64-bit DC, enhanced DC sync when offered.
        let features = 0x0003 | if cfg.dc { 0x0004 | 0x0008 | 0x0100 } else { 0 };
        esc.put16(FEATURES, features);
        // PDI operational, watchdog reloaded, link + communication on port 0, ports 1-3 loops closed.
        esc.put16(
            DL_STATUS,
            0x0001 | 0x0002 | 0x0010 | 0x0200 | 0x0400 | 0x1000 | 0x4000,
        );
        esc.put16(WD_DIVIDER, 2498); // 100 µs ticks
        esc.put16(WD_PDI, 1000);
        esc.put16(WD_SM, 1000); // 100 ms
        esc.put16(WD_SM_STATUS, 0x0001);
        esc.sii_ctl = if cfg.sii_read_8 { SII_CTL_READ_8 } else { 0 }
            | if esc.sii.len() > 2048 {
                SII_CTL_ADDR_16
            } else {
                0
            };
        esc.put16(SII_CONTROL, esc.sii_ctl);
        let alias = esc.sii_word(4);
        esc.put16(STATION_ALIAS, alias);
        esc.mirror_al();
        Ok(esc)
    }

    pub fn app(&self) -> &A {
        &self.app
    }
    pub fn app_mut(&mut self) -> &mut A {
        &mut self.app
    }
    pub fn al_state(&self) -> AlState {
        self.al
    }
    pub fn al_error(&self) -> bool {
        self.al_error
    }
    pub fn al_status_code(&self) -> AlStatusCode {
        self.al_code
    }
    pub fn station_address(&self) -> u16 {
        self.get16(STATION_ADDRESS)
    }
    pub fn stats(&self) -> EscStats {
        self.stats
    }
    pub fn mailbox_stats(&self) -> super::mailbox::MailboxStats {
        self.mbx.stats
    }
    /// Timing model of the process data. `false` (the default, as a real ESC): the inputs a frame reads
    /// were sampled before it came, so they show the outputs of the frame before. `true`: a frame's
    /// outputs are applied first (in lockstep: one plant period) and its inputs sampled after, in the same
    /// frame: the lockstep of the CAN simulator, whose sample at SYNC already shows the period that SYNC
    /// starts (one period earlier than a real drive can show it).
    pub fn set_inputs_after_outputs(&mut self, on: bool) {
        self.inputs_after_outputs = on;
    }

    pub fn faults_mut(&mut self) -> &mut EscFaults {
        &mut self.faults
    }
    /// The SII image (word-addressed EEPROM content).
    pub fn sii_image(&self) -> &[u8] {
        &self.sii
    }
    /// Register or RAM bytes as the MainDevice would read them (no side effects; 0 beyond the memory).
    pub fn peek(&self, addr: u16, out: &mut [u8]) {
        for (i, b) in out.iter_mut().enumerate() {
            *b = self.mem.get(usize::from(addr) + i).copied().unwrap_or(0);
        }
    }
    /// SYNC0 pulses: next one, in the caller's time base.
    pub fn next_sync0_ns(&self) -> Option<u64> {
        let t = self.sync0_next?;
        let sys_now = self.system_time(self.now);
        Some(self.now.wrapping_add(t.wrapping_sub(sys_now)))
    }

    /// Fault: the SubDevice leaves OP on its own (e.g. an application error): SAFE-OP + error + `code`.
    pub fn drop_out_of_op(&mut self, code: AlStatusCode) {
        if self.al == AlState::Op {
            let _ = self.app.al_state_change(AlState::Op, AlState::SafeOp);
            self.al = AlState::SafeOp;
        }
        self.set_error(code);
    }

    /// Another SubDevice follows on port 1 (a line's ESCs but the last): port 1 shows link and
    /// communication with its loop open in the DL status, as a MainDevice's topology scan expects of a
    /// pass-through device. Off (the default): port 1's loop closed, the segment's end.
    pub fn set_downstream(&mut self, on: bool) {
        let port1 = DL_LINK_PORT1 | DL_SIGNAL_PORT1;
        let mut v = self.get16(DL_STATUS) & !(port1 | DL_LOOP_PORT1);
        v |= if on { port1 } else { DL_LOOP_PORT1 };
        self.put16(DL_STATUS, v);
    }

    /// Time-driven work without a frame: SII busy, SM watchdog, SYNC0.
    pub fn poll(&mut self, now_ns: u64) {
        self.now = now_ns;
        self.timers();
    }

    /// Process one Ethernet frame in place. `Ok(n)`: send `frame[..n]` back (to the MainDevice, as the
    /// last SubDevice of the segment does); `Err`: no reply. As on a real ESC, which works on the frame
    /// while it passes, the datagrams before a malformed one have taken effect.
    pub fn process_frame(&mut self, frame: &mut [u8], now_ns: u64) -> Result<usize, FrameError> {
        if frame.len() < ETH_HEADER + 2 {
            return Err(FrameError::TooShort(frame.len()));
        }
        let mut off = 12;
        let mut ety = u16::from_be_bytes([frame[12], frame[13]]);
        if ety == 0x8100 {
            if frame.len() < ETH_HEADER + 6 {
                return Err(FrameError::TooShort(frame.len()));
            }
            off = 16;
            ety = u16::from_be_bytes([frame[16], frame[17]]);
        }
        if ety != ETHERTYPE_ECAT {
            return Err(FrameError::NotEtherCat(ety));
        }
        if self.faults.link_down || self.faults.lose_frames > 0 {
            self.faults.lose_frames = self.faults.lose_frames.saturating_sub(1);
            self.stats.lost += 1;
            return Err(FrameError::Lost);
        }
        let hdr = off + 2;
        let h = u16::from_le_bytes([frame[hdr], frame[hdr + 1]]);
        let ty = (h >> 12) as u8;
        if ty != 1 {
            return Err(FrameError::UnsupportedType(ty));
        }
        let len = usize::from(h & 0x07FF);
        let start = hdr + 2;
        let end = start + len;
        if end > frame.len() {
            return Err(FrameError::Truncated(hdr));
        }
        self.stats.frames += 1;
        self.now = now_ns;
        self.timers();
        self.refresh_inputs();
        let mut pos = start;
        loop {
            if pos + DG_HEADER + DG_WKC > end {
                return Err(FrameError::Truncated(pos));
            }
            let c = frame[pos];
            let mut adp = u16::from_le_bytes([frame[pos + 2], frame[pos + 3]]);
            let ado = u16::from_le_bytes([frame[pos + 4], frame[pos + 5]]);
            let logical = u32::from_le_bytes([
                frame[pos + 2],
                frame[pos + 3],
                frame[pos + 4],
                frame[pos + 5],
            ]);
            let lw = u16::from_le_bytes([frame[pos + 6], frame[pos + 7]]);
            let dlen = usize::from(lw & 0x07FF);
            let data_start = pos + DG_HEADER;
            let wkc_at = data_start + dlen;
            if wkc_at + DG_WKC > end {
                return Err(FrameError::Truncated(pos));
            }
            self.stats.datagrams += 1;
            let inc = self.datagram(c, &mut adp, ado, logical, &mut frame[data_start..wkc_at]);
            if !matches!(c, cmd::LRD | cmd::LWR | cmd::LRW) {
                frame[pos + 2..pos + 4].copy_from_slice(&adp.to_le_bytes());
            }
            let wkc = u16::from_le_bytes([frame[wkc_at], frame[wkc_at + 1]]).wrapping_add(inc);
            frame[wkc_at..wkc_at + 2].copy_from_slice(&wkc.to_le_bytes());
            pos = wkc_at + DG_WKC;
            if lw & 0x8000 == 0 {
                break;
            }
        }
        self.end_frame();
        // The first SubDevice marks the source MAC locally administered (ETG.1000.4 §5.3).
        frame[6] |= 0x02;
        Ok(frame.len())
    }

    /// One datagram; returns the working counter increment.
    fn datagram(&mut self, c: u8, adp: &mut u16, ado: u16, logical: u32, data: &mut [u8]) -> u16 {
        let station = self.station_address();
        let (addressed, auto) = match c {
            cmd::APRD | cmd::APWR | cmd::APRW | cmd::ARMW => (*adp == 0, true),
            cmd::FPRD | cmd::FPWR | cmd::FPRW | cmd::FRMW => (*adp == station, false),
            cmd::BRD | cmd::BWR | cmd::BRW => (true, true),
            _ => (false, false),
        };
        if auto {
            *adp = adp.wrapping_add(1);
        }
        match c {
            cmd::APRD | cmd::FPRD if addressed => u16::from(self.phys_read(ado, data, false)),
            cmd::APWR | cmd::FPWR | cmd::BWR if addressed => u16::from(self.phys_write(ado, data)),
            cmd::BRD => u16::from(self.phys_read(ado, data, true)),
            cmd::APRW | cmd::FPRW | cmd::BRW if addressed => {
                let mut incoming = [0u8; MAX_DATAGRAM];
                let n = data.len();
                incoming[..n].copy_from_slice(data);
                let r = self.phys_read(ado, data, c == cmd::BRW);
                let w = self.phys_write(ado, &incoming[..n]);
                u16::from(r) + 2 * u16::from(w)
            }
            cmd::ARMW | cmd::FRMW => {
                if addressed {
                    u16::from(self.phys_read(ado, data, false))
                } else {
                    u16::from(self.phys_write(ado, data))
                }
            }
            cmd::LRD | cmd::LWR | cmd::LRW => self.logical(c, logical, data),
            _ => 0,
        }
    }

    /// FMMU `f`'s overlap with the logical range `la..la + n`: offset in the datagram, length, physical
    /// address, FMMU type.
    fn fmmu_span(&self, f: usize, la: u64, n: usize) -> Option<(usize, usize, u16, u8)> {
        let base = FMMU_BASE + FMMU_LEN * f as u16;
        let ls = u64::from(self.get32(base));
        let flen = u64::from(self.get16(base + 4));
        let ps = u64::from(self.get16(base + 8));
        let ty = self.get8(base + 11);
        if self.get8(base + 12) & 0x01 == 0 || flen == 0 {
            return None;
        }
        let a0 = la.max(ls);
        let a1 = (la + n as u64).min(ls + flen);
        if a0 >= a1 {
            return None;
        }
        let p = u16::try_from(ps + (a0 - ls)).ok()?;
        Some(((a0 - la) as usize, (a1 - a0) as usize, p, ty))
    }

    fn logical(&mut self, c: u8, la: u32, data: &mut [u8]) -> u16 {
        let want_read = c != cmd::LWR;
        let want_write = c != cmd::LRD;
        let mut incoming = [0u8; MAX_DATAGRAM];
        let n = data.len();
        incoming[..n].copy_from_slice(data);
        let (mut did_read, mut did_write) = (false, false);
        let la = u64::from(la);
        // As a real ESC: each FMMU in turn reads (the inputs sampled before the frame) and writes. With
        // `inputs_after_outputs` every write goes first, then the inputs are sampled, then read.
        let split = self.inputs_after_outputs;
        for pass in [0u8, 1] {
            if pass == 1 {
                if !split {
                    break;
                }
                if did_write {
                    self.refresh_inputs();
                }
            }
            let (reads, writes) = match (split, pass) {
                (false, _) => (want_read, want_write),
                (true, 0) => (false, want_write),
                (true, _) => (want_read, false),
            };
            for f in 0..FMMUS {
                let Some((d, k, p, ty)) = self.fmmu_span(f, la, n) else {
                    continue;
                };
                if reads
                    && ty & FMMU_TYPE_READ != 0
                    && self.phys_read(p, &mut data[d..d + k], false)
                {
                    did_read = true;
                }
                if writes && ty & FMMU_TYPE_WRITE != 0 && self.phys_write(p, &incoming[d..d + k]) {
                    did_write = true;
                }
            }
        }
        match c {
            cmd::LRW => u16::from(did_read) + 2 * u16::from(did_write),
            _ => u16::from(did_read || did_write),
        }
    }

    fn sm(&self, n: usize) -> Sm {
        let base = SM_BASE + SM_LEN * n as u16;
        let start = usize::from(self.get16(base));
        let len = usize::from(self.get16(base + 2));
        let ctl = self.get8(base + 4);
        let enabled = self.get8(base + 6) & SM_ACT_ENABLE != 0;
        // An area outside the memory is empty (and its start clamped, so slices of it stay valid).
        let start = start.min(self.mem.len());
        let len = len.min(self.mem.len() - start);
        Sm {
            start,
            len,
            ctl,
            enabled,
        }
    }

    fn sm_status(&mut self, n: usize, set: u8, clear: u8) {
        let a = usize::from(SM_BASE + SM_LEN * n as u16 + 5);
        self.mem[a] = (self.mem[a] & !clear) | set;
    }

    fn mailbox_full(&self, n: usize) -> bool {
        self.get8(SM_BASE + SM_LEN * n as u16 + 5) & SM_STS_MBX_FULL != 0
    }

    /// A physical read of `out.len()` bytes at `addr` (`or`: BRD ORs into the datagram). `false`: refused
    /// (a mailbox SyncManager the MainDevice reads is empty), no working counter.
    fn phys_read(&mut self, addr: u16, out: &mut [u8], or: bool) -> bool {
        let start = usize::from(addr);
        let end = start + out.len();
        for n in 0..SYNC_MANAGERS {
            let sm = self.sm(n);
            if sm.mailbox() && !sm.ecat_writes() && sm.hits(start, end) && !self.mailbox_full(n) {
                return false;
            }
        }
        if overlaps(start, end, DC_SYSTEM_TIME, 8) {
            let t = self.system_time(self.now);
            self.put64(DC_SYSTEM_TIME, t);
        }
        for (i, b) in out.iter_mut().enumerate() {
            let v = self.mem.get(start + i).copied().unwrap_or(0);
            *b = if or { *b | v } else { v };
        }
        for n in 0..SYNC_MANAGERS {
            let sm = self.sm(n);
            if sm.ecat_writes() || !sm.covers_last(start, end) {
                continue;
            }
            if sm.mailbox() {
                self.sm_status(n, SM_STS_IRQ_READ, SM_STS_MBX_FULL | SM_STS_IRQ_WRITE);
            } else {
                self.sm_status(n, SM_STS_IRQ_READ, 0);
            }
        }
        true
    }

    /// A physical write; `false`: refused (the mailbox SyncManager written is still full).
    fn phys_write(&mut self, addr: u16, data: &[u8]) -> bool {
        let start = usize::from(addr);
        let end = start + data.len();
        let mut sms = [Sm {
            start: 0,
            len: 0,
            ctl: 0,
            enabled: false,
        }; SYNC_MANAGERS];
        for (n, slot) in sms.iter_mut().enumerate() {
            *slot = self.sm(n);
            if slot.mailbox() && slot.ecat_writes() && slot.hits(start, end) && self.mailbox_full(n)
            {
                return false;
            }
        }
        for (i, &v) in data.iter().enumerate() {
            let a = start + i;
            if a >= self.mem.len() || !ecat_writable(a) {
                continue;
            }
            // The MainDevice cannot write into an area it reads through a SyncManager.
            if a >= usize::from(PROCESS_RAM)
                && sms.iter().any(|s| !s.ecat_writes() && s.hits(a, a + 1))
            {
                continue;
            }
            self.mem[a] = v;
        }
        self.after_write(start, end, data, &sms);
        true
    }

    fn after_write(&mut self, start: usize, end: usize, data: &[u8], sms: &[Sm; SYNC_MANAGERS]) {
        if overlaps(start, end, AL_CONTROL, 2) {
            let v = self.get16(AL_CONTROL);
            self.al_control(v);
        }
        if overlaps(start, end, SII_CONFIG, 1) {
            let a = usize::from(SII_CONFIG);
            self.mem[a] &= 0x01;
        }
        if overlaps(start, end, SII_CONTROL, 2) {
            let v = self.get16(SII_CONTROL);
            self.sii_command(v);
        }
        if overlaps(start, end, DC_TIME_PORT0, 4) {
            self.latch_receive_times();
        }
        if overlaps(start, end, DC_SYSTEM_TIME, 8) {
            self.system_time_write(start, data);
        }
        if overlaps(start, end, DC_ACTIVATION, 1) {
            self.dc_activation();
        }
        if overlaps(start, end, SM_BASE, SM_LEN * SYNC_MANAGERS as u16) {
            for n in 0..SYNC_MANAGERS {
                let en = self.sm(n).enabled;
                if en != self.sm_enabled[n] {
                    self.sm_enabled[n] = en;
                    self.sm_status(n, 0, 0xFF);
                    if n == 0 {
                        self.mbx_request_pending = false;
                    }
                }
            }
        }
        if end <= usize::from(PROCESS_RAM) {
            return;
        }
        for (n, sm) in sms.iter().enumerate() {
            if !sm.ecat_writes() || !sm.covers_last(start, end) {
                continue;
            }
            self.sm_status(n, SM_STS_IRQ_WRITE, 0);
            if sm.mailbox() {
                self.sm_status(n, SM_STS_MBX_FULL, 0);
                self.mbx_request_pending = true;
                self.stats.mailbox_requests += 1;
            } else {
                if sm.ctl & SM_CTL_WATCHDOG != 0 {
                    self.wd_last = self.now;
                    self.wd_expired = false;
                    let s = self.get16(WD_SM_STATUS) | 0x0001;
                    self.put16(WD_SM_STATUS, s);
                }
                self.stats.outputs_written += 1;
                if self.al == AlState::Op && !self.al_error {
                    let (s, e) = (sm.start, sm.end());
                    self.app.outputs(&self.mem[s..e], self.now);
                }
            }
        }
    }

    fn end_frame(&mut self) {
        if self.mbx_request_pending && self.al != AlState::Init && self.mbx_reply_len.is_none() {
            self.mbx_request_pending = false;
            let sm0 = self.sm(0);
            let sm1 = self.sm(1);
            let l0 = sm0.len.min(MAX_MAILBOX);
            self.mbx_req[..l0].copy_from_slice(&self.mem[sm0.start..sm0.start + l0]);
            self.sm_status(0, 0, SM_STS_MBX_FULL);
            let l1 = sm1.len.min(MAX_MAILBOX);
            self.mbx_reply_len = self.mbx.handle(
                &self.mbx_req[..l0],
                &mut self.mbx_reply[..l1],
                &mut self.app,
            );
        }
        if let Some(n) = self.mbx_reply_len {
            let sm1 = self.sm(1);
            if sm1.enabled && sm1.len >= n && !self.mailbox_full(1) {
                self.mem[sm1.start..sm1.end()].fill(0);
                self.mem[sm1.start..sm1.start + n].copy_from_slice(&self.mbx_reply[..n]);
                self.sm_status(1, SM_STS_MBX_FULL, 0);
                self.mbx_reply_len = None;
            }
        }
    }

    fn refresh_inputs(&mut self) {
        if self.faults.freeze_inputs || !matches!(self.al, AlState::SafeOp | AlState::Op) {
            return;
        }
        let sm = self.sm(3);
        if sm.enabled && sm.len > 0 && !sm.ecat_writes() {
            self.app.inputs(&mut self.mem[sm.start..sm.end()], self.now);
        }
    }

    fn get8(&self, a: u16) -> u8 {
        self.mem.get(usize::from(a)).copied().unwrap_or(0)
    }
    fn get16(&self, a: u16) -> u16 {
        u16::from_le_bytes([self.get8(a), self.get8(a.wrapping_add(1))])
    }
    fn get32(&self, a: u16) -> u32 {
        u32::from(self.get16(a)) | (u32::from(self.get16(a.wrapping_add(2))) << 16)
    }
    fn get64(&self, a: u16) -> u64 {
        u64::from(self.get32(a)) | (u64::from(self.get32(a.wrapping_add(4))) << 32)
    }
    fn put_bytes(&mut self, a: u16, bytes: &[u8]) {
        for (i, &b) in bytes.iter().enumerate() {
            if let Some(m) = self.mem.get_mut(usize::from(a) + i) {
                *m = b;
            }
        }
    }
    fn put16(&mut self, a: u16, v: u16) {
        self.put_bytes(a, &v.to_le_bytes());
    }
    fn put32(&mut self, a: u16, v: u32) {
        self.put_bytes(a, &v.to_le_bytes());
    }
    fn put64(&mut self, a: u16, v: u64) {
        self.put_bytes(a, &v.to_le_bytes());
    }
}

/// Bytes the MainDevice may change with a write (others are read-only or handled by side effects).
fn ecat_writable(a: usize) -> bool {
    let fmmu_end = usize::from(FMMU_BASE) + FMMUS * usize::from(FMMU_LEN);
    let sm_end = usize::from(SM_BASE) + SYNC_MANAGERS * usize::from(SM_LEN);
    match a {
        0x0010..=0x0011 | 0x0100..=0x0103 | 0x0120..=0x0121 | 0x0200..=0x0201 => true,
        0x0400..=0x0401 | 0x0410..=0x0411 | 0x0420..=0x0421 => true,
        0x0500 | 0x0502..=0x050F => true,
        _ if (usize::from(FMMU_BASE)..fmmu_end).contains(&a) => {
            (a - usize::from(FMMU_BASE)) % 16 <= 12
        }
        _ if (usize::from(SM_BASE)..sm_end).contains(&a) => {
            !matches!((a - usize::from(SM_BASE)) % 8, 5 | 7)
        }
        0x0920..=0x092B | 0x0930..=0x0935 | 0x0980..=0x0981 | 0x0990..=0x0997 | 0x09A0..=0x09A7 => {
            true
        }
        _ => a >= usize::from(PROCESS_RAM),
    }
}
