//! `SimDrive`: the simulated CiA 402 drive, sensor board and plant of `sea-sim run` (`crate::sim::SimNode`,
//! unchanged) behind the ESC, as an [`EscApplication`]. The node keeps speaking CANopen inside: SDOs are
//! forwarded to its SDO server (so objects, values and abort codes are the CAN face's), outputs become
//! its RPDO1, SYNC0 (or, without DC, each complete outputs buffer) becomes its SYNC, and its TPDO1 and
//! sensor frame fill the inputs; outside OP (SAFE-OP inputs stay valid) the inputs refresh sends a SYNC
//! once per period. AL state changes map to NMT: SAFE-OP / OP = operational, PRE-OP =
//! pre-operational. The EtherCAT-only objects are answered here: 0x1C00, 0x1C12/0x1C13 (PDO assignment),
//! 0x1A01 (sensor TxPDO) and 0x2100 (sensor values).
//!
//! Leaving OP and an SM watchdog expiry both send zero torque with "disable voltage" at once.
//! No allocation after `new` (the node's and this adapter's state are fixed-size).

use super::{AlState, AlStatusCode, EscApplication, Identity};
use crate::io::can::CanFrame;
use crate::io::canopen::nmt::{NmtCommand, NmtTarget, encode_nmt, encode_sync};
use crate::io::canopen::pdo::{Rpdo1, Tpdo1};
use crate::io::canopen::sdo::{
    Expedited, Initiate, ObjAddr, SdoAbort, SdoRequest, SdoResponse, Segment,
};
use crate::io::canopen::{CobKind, NodeId, classify};
use crate::io::sensor::{RawSample, SHIPPED_DBC, SensorLayout};
use crate::sim::{SimError, SimNode, SimOutput, SimParams};
use sead_od::index;

pub const RXPDO: u16 = index::RPDO1_MAP;
pub const TXPDO_DRIVE: u16 = index::TPDO1_MAP;
pub const TXPDO_SENSOR: u16 = index::TPDO1_MAP + 1;
pub const SENSOR_OBJECT: u16 = 0x2100;
const TXPDO_SENSOR_MAP: [u32; 4] = [0x2100_0110, 0x2100_0210, 0x2100_0320, 0x2100_0408];
const RXPDO_BYTES: usize = 4;
const TXPDO_DRIVE_BYTES: usize = 8;
const TXPDO_SENSOR_BYTES: usize = 9;

/// Counters for tests and the runner's log.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimDriveStats {
    pub syncs: u64,
    pub sdo_forwarded: u64,
    /// SDO requests the node did not answer.
    pub sdo_unanswered: u64,
    pub tpdos: u64,
    pub sensor_frames: u64,
    pub safe_stops: u64,
}

/// The adapter.
pub struct SimDrive {
    node: SimNode,
    id: NodeId,
    layout: SensorLayout,
    now: u64,
    tpdo: Tpdo1,
    sensor: RawSample,
    sdo_reply: Option<CanFrame>,
    /// SYNC0 drives the node's SYNC (DC mode); until the first pulse, outputs do.
    dc_sync: bool,
    al: AlState,
    last_sync_ns: Option<u64>,
    period_ns: u64,
    rx_count: u8,
    tx_assign: [u16; 2],
    tx_count: u8,
    pub stats: SimDriveStats,
}

fn put(buf: &mut [u8], bytes: &[u8]) -> Result<usize, SdoAbort> {
    buf.get_mut(..bytes.len())
        .ok_or(SdoAbort::OutOfMemory)?
        .copy_from_slice(bytes);
    Ok(bytes.len())
}

fn le(data: &[u8]) -> u32 {
    let mut b = [0u8; 4];
    let n = data.len().min(4);
    b[..n].copy_from_slice(&data[..n]);
    u32::from_le_bytes(b)
}

impl SimDrive {
    /// Build the node (plant at rest, drive in pre-operational) behind the adapter.
    pub fn new(params: &SimParams) -> Result<Self, SimError> {
        let mut node = SimNode::new(params)?;
        node.actuate_outputs_on_sync();
        let id = NodeId::new(params.node_id)?;
        let layout = SensorLayout::from_dbc(SHIPPED_DBC)?;
        let mut d = Self {
            node,
            id,
            layout,
            now: 0,
            tpdo: Tpdo1::default(),
            sensor: RawSample::default(),
            sdo_reply: None,
            dc_sync: false,
            al: AlState::Init,
            last_sync_ns: None,
            period_ns: 0,
            rx_count: 1,
            tx_assign: [TXPDO_DRIVE, TXPDO_SENSOR],
            tx_count: 2,
            stats: SimDriveStats::default(),
        };
        d.period_ns = d.node.period_ns();
        d.drain();
        Ok(d)
    }

    /// The node behind the adapter (plant truth, power state, counters).
    pub fn stats(&self) -> SimDriveStats {
        self.stats
    }

    /// SYNC0 (not each frame's outputs) drives the node's SYNC.
    pub fn dc_synchronous(&self) -> bool {
        self.dc_sync
    }

    pub fn node(&self) -> &SimNode {
        &self.node
    }

    /// Identity object 0x1018 of the node, for the SII.
    pub fn identity(&mut self) -> Identity {
        let mut sub = |s: u8| {
            let mut b = [0u8; 4];
            self.upload(index::IDENTITY, s, &mut b)
                .map_or(0, |n| le(&b[..n]))
        };
        Identity {
            vendor_id: sub(1),
            product_code: sub(2),
            revision: sub(3),
            serial: sub(4),
        }
    }

    fn send(&mut self, frame: &CanFrame) {
        self.node.handle(frame, self.now);
        self.drain();
    }

    fn drain(&mut self) {
        while let Some(out) = self.node.pop() {
            let SimOutput::Frame(f) = out else { continue };
            if !f.is_extended() && f.id() == self.layout.dbc_id {
                if let Some(raw) = self.layout.decode_raw(f.data()) {
                    self.sensor = raw;
                    self.stats.sensor_frames += 1;
                }
                continue;
            }
            match classify(&f, self.id) {
                CobKind::Tpdo1 => {
                    if let Ok(t) = Tpdo1::decode(&f) {
                        self.tpdo = t;
                        self.stats.tpdos += 1;
                    }
                }
                CobKind::SdoResponse => self.sdo_reply = Some(f),
                _ => {}
            }
        }
    }

    fn sync(&mut self) {
        self.stats.syncs += 1;
        self.last_sync_ns = Some(self.now);
        self.send(&encode_sync());
    }

    fn safe_stop(&mut self) {
        self.stats.safe_stops += 1;
        let f = Rpdo1 {
            controlword: 0,
            target_torque: 0,
        }
        .encode(self.id);
        self.send(&f);
        self.sync();
    }

    fn nmt(&mut self, cmd: NmtCommand) {
        let f = encode_nmt(cmd, NmtTarget::Node(self.id));
        self.send(&f);
    }

    fn exchange(&mut self, req: SdoRequest) -> Result<SdoResponse, SdoAbort> {
        self.stats.sdo_forwarded += 1;
        self.sdo_reply = None;
        self.send(&req.to_frame(self.id));
        let Some(f) = self.sdo_reply.take() else {
            self.stats.sdo_unanswered += 1;
            return Err(SdoAbort::Timeout);
        };
        SdoResponse::from_bytes(f.data()).map_err(|_| SdoAbort::General)
    }

    fn upload(&mut self, index: u16, sub: u8, buf: &mut [u8]) -> Result<usize, SdoAbort> {
        let addr = ObjAddr::new(index, sub);
        match self.exchange(SdoRequest::InitiateUpload { addr })? {
            SdoResponse::InitiateUpload {
                init: Initiate::Expedited(e),
                ..
            } => put(buf, e.data()),
            SdoResponse::InitiateUpload {
                init: Initiate::Segmented { .. },
                ..
            } => {
                let (mut n, mut toggle) = (0, false);
                loop {
                    match self.exchange(SdoRequest::UploadSegment { toggle })? {
                        SdoResponse::UploadSegment { seg, last, .. } => {
                            n += put(buf.get_mut(n..).ok_or(SdoAbort::OutOfMemory)?, seg.data())?;
                            if last {
                                return Ok(n);
                            }
                            toggle = !toggle;
                        }
                        SdoResponse::Abort { abort, .. } => return Err(abort),
                        _ => return Err(SdoAbort::General),
                    }
                }
            }
            SdoResponse::Abort { abort, .. } => Err(abort),
            _ => Err(SdoAbort::General),
        }
    }

    fn download(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
        let addr = ObjAddr::new(index, sub);
        let init = match Expedited::new(data) {
            Some(e) => Initiate::Expedited(e),
            None => Initiate::Segmented {
                size: Some(data.len() as u32),
            },
        };
        match self.exchange(SdoRequest::InitiateDownload { addr, init })? {
            SdoResponse::InitiateDownload { .. } => {}
            SdoResponse::Abort { abort, .. } => return Err(abort),
            _ => return Err(SdoAbort::General),
        }
        if matches!(init, Initiate::Expedited(_)) {
            return Ok(());
        }
        let (mut at, mut toggle) = (0, false);
        while at < data.len() {
            let (seg, n) = Segment::from_prefix(&data[at..]);
            at += n;
            let last = at == data.len();
            match self.exchange(SdoRequest::DownloadSegment { toggle, seg, last })? {
                SdoResponse::DownloadSegment { .. } => toggle = !toggle,
                SdoResponse::Abort { abort, .. } => return Err(abort),
                _ => return Err(SdoAbort::General),
            }
        }
        Ok(())
    }

    /// Objects only the EtherCAT face has; `None`: ask the node.
    fn local_read(&self, index: u16, sub: u8, buf: &mut [u8]) -> Option<Result<usize, SdoAbort>> {
        let s = &self.sensor;
        Some(match (index, sub) {
            (index::SM_COMM_TYPE, 0) => put(buf, &[4]),
            (index::SM_COMM_TYPE, 1..=4) => put(buf, &[sub]),
            (index::SM2_PDO_ASSIGN, 0) => put(buf, &[self.rx_count]),
            (index::SM2_PDO_ASSIGN, 1) => put(buf, &RXPDO.to_le_bytes()),
            (index::SM3_PDO_ASSIGN, 0) => put(buf, &[self.tx_count]),
            (index::SM3_PDO_ASSIGN, 1..=2) => {
                put(buf, &self.tx_assign[usize::from(sub) - 1].to_le_bytes())
            }
            (TXPDO_SENSOR, 0) => put(buf, &[4]),
            (TXPDO_SENSOR, 1..=4) => {
                put(buf, &TXPDO_SENSOR_MAP[usize::from(sub) - 1].to_le_bytes())
            }
            (SENSOR_OBJECT, 0) => put(buf, &[4]),
            (SENSOR_OBJECT, 1) => put(buf, &s.spring_adc.to_le_bytes()),
            (SENSOR_OBJECT, 2) => put(buf, &s.joint_adc.to_le_bytes()),
            (SENSOR_OBJECT, 3) => put(buf, &s.encoder_counts.to_le_bytes()),
            (SENSOR_OBJECT, 4) => put(buf, &[s.counter]),
            (
                index::SM_COMM_TYPE
                | index::SM2_PDO_ASSIGN
                | index::SM3_PDO_ASSIGN
                | TXPDO_SENSOR
                | SENSOR_OBJECT,
                _,
            ) => Err(SdoAbort::NoSuchSubIndex),
            _ => return None,
        })
    }

    fn pdo_bytes(pdo: u16) -> usize {
        match pdo {
            TXPDO_DRIVE => TXPDO_DRIVE_BYTES,
            TXPDO_SENSOR => TXPDO_SENSOR_BYTES,
            _ => 0,
        }
    }
}

impl EscApplication for SimDrive {
    fn sdo_read(&mut self, index: u16, sub: u8, buf: &mut [u8]) -> Result<usize, SdoAbort> {
        match self.local_read(index, sub, buf) {
            Some(r) => r,
            None => self.upload(index, sub, buf),
        }
    }

    fn sdo_write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
        let v = le(data);
        let len_is = |n: usize| match data.len() {
            l if l == n => Ok(()),
            l if l > n => Err(SdoAbort::LengthTooHigh),
            _ => Err(SdoAbort::LengthTooLow),
        };
        match (index, sub) {
            (index::SM2_PDO_ASSIGN | index::SM3_PDO_ASSIGN, 0) => len_is(1)?,
            (index::SM2_PDO_ASSIGN | index::SM3_PDO_ASSIGN, _) => len_is(2)?,
            (index::SM_COMM_TYPE | TXPDO_SENSOR | SENSOR_OBJECT, _) => {
                return Err(SdoAbort::ReadOnly);
            }
            _ => return self.download(index, sub, data),
        }
        match (index, sub) {
            (index::SM2_PDO_ASSIGN, 0) if v <= 1 => self.rx_count = v as u8,
            (index::SM2_PDO_ASSIGN, 1) if v as u16 == RXPDO => {}
            (index::SM3_PDO_ASSIGN, 0) if v <= 2 => self.tx_count = v as u8,
            (index::SM3_PDO_ASSIGN, 1..=2) if matches!(v as u16, TXPDO_DRIVE | TXPDO_SENSOR) => {
                self.tx_assign[usize::from(sub) - 1] = v as u16;
            }
            (index::SM2_PDO_ASSIGN, 2..) | (index::SM3_PDO_ASSIGN, 3..) => {
                return Err(SdoAbort::NoSuchSubIndex);
            }
            _ => return Err(SdoAbort::InvalidValue),
        }
        Ok(())
    }

    fn output_len(&self) -> usize {
        usize::from(self.rx_count) * RXPDO_BYTES
    }

    fn input_len(&self) -> usize {
        self.tx_assign[..usize::from(self.tx_count)]
            .iter()
            .map(|&p| Self::pdo_bytes(p))
            .sum()
    }

    fn outputs(&mut self, pdo: &[u8], now_ns: u64) {
        self.now = now_ns;
        if self.rx_count == 1 && pdo.len() >= RXPDO_BYTES {
            let rpdo = Rpdo1 {
                controlword: u16::from_le_bytes([pdo[0], pdo[1]]),
                target_torque: i16::from_le_bytes([pdo[2], pdo[3]]),
            };
            self.send(&rpdo.encode(self.id));
        }
        if !self.dc_sync {
            self.sync();
        }
    }

    fn inputs(&mut self, pdo: &mut [u8], now_ns: u64) {
        self.now = now_ns;
        self.node.poll(now_ns);
        self.drain();
        let due = self
            .last_sync_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= self.period_ns);
        if self.al == AlState::SafeOp && !self.dc_sync && due {
            self.sync();
        }
        let (t, s) = (self.tpdo, self.sensor);
        let mut at = 0;
        for &p in &self.tx_assign[..usize::from(self.tx_count)] {
            let n = Self::pdo_bytes(p);
            let Some(dst) = pdo.get_mut(at..at + n) else {
                break;
            };
            if p == TXPDO_DRIVE {
                dst[0..2].copy_from_slice(&t.statusword.to_le_bytes());
                dst[2..4].copy_from_slice(&t.torque_actual.to_le_bytes());
                dst[4..8].copy_from_slice(&t.position_actual.to_le_bytes());
            } else {
                dst[0..2].copy_from_slice(&s.spring_adc.to_le_bytes());
                dst[2..4].copy_from_slice(&s.joint_adc.to_le_bytes());
                dst[4..8].copy_from_slice(&s.encoder_counts.to_le_bytes());
                dst[8] = s.counter;
            }
            at += n;
        }
    }

    fn al_state_change(&mut self, from: AlState, to: AlState) -> Result<(), AlStatusCode> {
        self.al = to;
        if from == AlState::Op {
            self.safe_stop();
        }
        match to {
            AlState::SafeOp | AlState::Op => {
                if !matches!(from, AlState::SafeOp | AlState::Op) {
                    self.nmt(NmtCommand::Start);
                }
            }
            _ => {
                self.dc_sync = false;
                self.nmt(NmtCommand::EnterPreOperational);
            }
        }
        Ok(())
    }

    fn watchdog_expired(&mut self, now_ns: u64) {
        self.now = now_ns;
        self.safe_stop();
    }

    fn sync0(&mut self, now_ns: u64) {
        self.now = now_ns;
        self.dc_sync = true;
        self.sync();
    }

    fn torque_actual(&self) -> Option<i16> {
        Some(self.tpdo.torque_actual)
    }
}

/// Why the simulated EtherCAT drive could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimEscError {
    #[error("simulated drive: {0}")]
    Sim(#[from] SimError),
    #[error("ESC: {0}")]
    Esc(#[from] super::EscError),
}

/// The simulated drive behind an ESC configured like [`super::demo::esc_config`], with the node's identity
/// (index::IDENTITY) in the SII.
pub fn sim_esc(params: &SimParams) -> Result<super::Esc<SimDrive>, SimEscError> {
    let mut app = SimDrive::new(params)?;
    let mut cfg = super::demo::esc_config();
    cfg.sii.identity = app.identity();
    Ok(super::Esc::new(&cfg, app)?)
}
