//! A scripted CiA 402 drive for the master's tests: a small object dictionary behind an SDO server
//! (expedited and segmented), NMT, heartbeat, TPDO1 on SYNC, the 402 state machine driven by RPDO1.
//! Test-only; the real emulated drive lives in the simulator.

use std::collections::BTreeMap;

use sead::io::can::CanFrame;
use sead::io::canopen::emcy::Emcy;
use sead::io::canopen::nmt::{
    NmtCommand, NmtState, NmtTarget, decode_nmt, encode_heartbeat, is_sync,
};
use sead::io::canopen::pdo::{Rpdo1, Tpdo1};
use sead::io::canopen::sdo::{
    Expedited, Initiate, ObjAddr, SdoAbort, SdoRequest, SdoResponse, Segment,
};
use sead::io::canopen::{CobKind, NodeId, classify};
use sead::io::cia402::{Cia402State, Command, cw, transition};
use sead::io::sensor::{Linear, SensorScaling};

/// Plain sensor scaling (no offsets) over the full 12-bit ADC range.
pub fn sensor_params() -> SensorScaling {
    let lin = |scale| Linear { scale, offset: 0.0 };
    SensorScaling {
        can_id: 0x120,
        encoder: lin(1e-4),
        spring: lin(0.25),
        joint: lin(1e-3),
        spring_adc_range: (0, 4095),
        joint_adc_range: (0, 4095),
    }
}

pub struct TestDrive {
    pub node: NodeId,
    pub od: BTreeMap<(u16, u8), Vec<u8>>,
    pub read_only: Vec<(u16, u8)>,
    pub nmt: NmtState,
    pub state: Cia402State,
    pub last_cw: u16,
    pub target_torque: i16,
    pub heartbeat_on: bool,
    pub next_hb_ns: u64,
    /// Ignore SDO requests (to provoke timeouts).
    pub sdo_mute: bool,
    /// Steps the 402 machine refuses to take (to provoke enable timeouts).
    pub stuck_in: Option<Cia402State>,
    seg_down: Option<(ObjAddr, Vec<u8>, bool)>,
    seg_up: Option<(Vec<u8>, usize, bool)>,
    pub position: i32,
}

impl TestDrive {
    pub fn new(node: NodeId) -> Self {
        let mut od = BTreeMap::new();
        let mut put = |i: u16, s: u8, v: &[u8]| {
            od.insert((i, s), v.to_vec());
        };
        put(0x1000, 0, &0x0002_0192u32.to_le_bytes());
        put(0x1008, 0, b"sead test drive 402");
        put(0x2100, 0, b"scratch");
        put(0x1017, 0, &0u16.to_le_bytes());
        for base in [0x1400u16, 0x1800] {
            put(base, 1, &0u32.to_le_bytes());
            put(base, 2, &[0xFF]);
        }
        put(0x1600, 0, &[0]);
        put(0x1A00, 0, &[0]);
        for s in 1..=4 {
            put(0x1600, s, &0u32.to_le_bytes());
            put(0x1A00, s, &0u32.to_le_bytes());
        }
        put(0x6060, 0, &[0]);
        put(0x6061, 0, &[0]);
        put(0x6076, 0, &100u32.to_le_bytes()); // 100 mNm rated
        Self {
            node,
            od,
            read_only: vec![(0x1000, 0), (0x1008, 0), (0x6061, 0), (0x6076, 0)],
            nmt: NmtState::PreOperational,
            state: Cia402State::SwitchOnDisabled,
            last_cw: 0,
            target_torque: 0,
            heartbeat_on: true,
            next_hb_ns: 0,
            sdo_mute: false,
            stuck_in: None,
            seg_down: None,
            seg_up: None,
            position: 0,
        }
    }

    pub fn hb_period_ns(&self) -> u64 {
        let v = &self.od[&(0x1017, 0)];
        u64::from(u16::from_le_bytes([v[0], v[1]])) * 1_000_000
    }

    /// Heartbeats due at `now`.
    pub fn tick(&mut self, now_ns: u64, out: &mut Vec<CanFrame>) {
        let p = self.hb_period_ns();
        if p > 0 && self.heartbeat_on && now_ns >= self.next_hb_ns {
            out.push(encode_heartbeat(self.node, self.nmt));
            self.next_hb_ns = now_ns + p;
        }
    }

    /// The drive faults (and sends an EMCY).
    pub fn inject_fault(&mut self, code: u16, out: &mut Vec<CanFrame>) {
        self.state = Cia402State::Fault;
        out.push(
            Emcy {
                code,
                register: 1,
                manufacturer: [0; 5],
            }
            .encode(self.node),
        );
    }

    pub fn handle(&mut self, f: &CanFrame, out: &mut Vec<CanFrame>) {
        if is_sync(f) {
            if self.nmt == NmtState::Operational {
                let sw = self.state.statusword_bits() | 0x0210;
                out.push(
                    Tpdo1 {
                        statusword: sw,
                        torque_actual: self.target_torque,
                        position_actual: self.position,
                    }
                    .encode(self.node),
                );
            }
            return;
        }
        match classify(f, self.node) {
            CobKind::Nmt => {
                if let Ok((cmd, target)) = decode_nmt(f)
                    && (target == NmtTarget::All || target == NmtTarget::Node(self.node))
                {
                    self.nmt = match cmd {
                        NmtCommand::Start => NmtState::Operational,
                        NmtCommand::Stop => NmtState::Stopped,
                        _ => NmtState::PreOperational,
                    };
                }
            }
            CobKind::Rpdo1 if self.nmt == NmtState::Operational => {
                if let Ok(r) = Rpdo1::decode(f) {
                    let edge =
                        r.controlword & cw::FAULT_RESET != 0 && self.last_cw & cw::FAULT_RESET == 0;
                    self.last_cw = r.controlword;
                    if self.stuck_in != Some(self.state) {
                        self.state =
                            transition(self.state, Command::from_controlword(r.controlword), edge);
                    }
                    self.target_torque = if self.state == Cia402State::OperationEnabled {
                        r.target_torque
                    } else {
                        0
                    };
                }
            }
            CobKind::SdoRequest if !self.sdo_mute => {
                if let Some(resp) = self.sdo(f.data()) {
                    out.push(resp.to_frame(self.node));
                }
            }
            _ => {}
        }
    }

    fn check(&self, a: ObjAddr) -> Result<(), SdoAbort> {
        if self.od.contains_key(&(a.index, a.sub)) {
            Ok(())
        } else if self.od.keys().any(|(i, _)| *i == a.index) {
            Err(SdoAbort::NoSuchSubIndex)
        } else {
            Err(SdoAbort::NoSuchObject)
        }
    }

    fn write(&mut self, a: ObjAddr, data: &[u8]) -> Result<(), SdoAbort> {
        self.check(a)?;
        if self.read_only.contains(&(a.index, a.sub)) {
            return Err(SdoAbort::ReadOnly);
        }
        let cur = &self.od[&(a.index, a.sub)];
        if cur.len() != data.len() && a.index != 0x2100 {
            return Err(SdoAbort::LengthMismatch);
        }
        self.od.insert((a.index, a.sub), data.to_vec());
        if (a.index, a.sub) == (0x6060, 0) {
            self.od.insert((0x6061, 0), data.to_vec());
        }
        Ok(())
    }

    fn sdo(&mut self, data: &[u8]) -> Option<SdoResponse> {
        let req = SdoRequest::from_bytes(data).ok()?;
        let abort = |addr, abort| Some(SdoResponse::Abort { addr, abort });
        match req {
            SdoRequest::InitiateDownload { addr, init } => match init {
                Initiate::Expedited(e) => match self.write(addr, e.data()) {
                    Ok(()) => Some(SdoResponse::InitiateDownload { addr }),
                    Err(a) => abort(addr, a),
                },
                Initiate::Segmented { .. } => match self.check(addr) {
                    Ok(()) => {
                        self.seg_down = Some((addr, Vec::new(), false));
                        Some(SdoResponse::InitiateDownload { addr })
                    }
                    Err(a) => abort(addr, a),
                },
            },
            SdoRequest::DownloadSegment { toggle, seg, last } => {
                let (addr, mut buf, t) = self.seg_down.take()?;
                if toggle != t {
                    return abort(addr, SdoAbort::ToggleNotAlternated);
                }
                buf.extend_from_slice(seg.data());
                if last {
                    if let Err(a) = self.write(addr, &buf) {
                        return abort(addr, a);
                    }
                } else {
                    self.seg_down = Some((addr, buf, !t));
                }
                Some(SdoResponse::DownloadSegment { toggle })
            }
            SdoRequest::InitiateUpload { addr } => {
                if let Err(a) = self.check(addr) {
                    return abort(addr, a);
                }
                let v = self.od[&(addr.index, addr.sub)].clone();
                if let Some(e) = Expedited::new(&v) {
                    Some(SdoResponse::InitiateUpload {
                        addr,
                        init: Initiate::Expedited(e),
                    })
                } else {
                    let size = v.len() as u32;
                    self.seg_up = Some((v, 0, false));
                    Some(SdoResponse::InitiateUpload {
                        addr,
                        init: Initiate::Segmented { size: Some(size) },
                    })
                }
            }
            SdoRequest::UploadSegment { toggle } => {
                let (v, off, t) = self.seg_up.take()?;
                if toggle != t {
                    return abort(ObjAddr::new(0, 0), SdoAbort::ToggleNotAlternated);
                }
                let (seg, n) = Segment::from_prefix(&v[off..]);
                let last = off + n == v.len();
                if !last {
                    self.seg_up = Some((v, off + n, !t));
                }
                Some(SdoResponse::UploadSegment { toggle, seg, last })
            }
            SdoRequest::Abort { .. } => {
                self.seg_down = None;
                self.seg_up = None;
                None
            }
        }
    }
}
