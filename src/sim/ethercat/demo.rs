//! `DemoDrive`: a small [`EscApplication`] with the CiA 402 torque mapping sead's EtherCAT face uses, so
//! the ESC can be exercised before the simulated drive + sensor board + plant is glued behind it.
//! The power state machine is the project's (`crate::io::cia402::transition`); torque actual follows the
//! target when operation is enabled; position integrates it; the sensor inputs count.
//!
//! PDOs: RxPDO 0x1600 = controlword 0x6040 (u16) + target torque 0x6071 (i16), assigned by 0x1C12;
//! TxPDO 0x1A00 = statusword 0x6041 (u16) + torque actual 0x6077 (i16) + position actual 0x6064 (i32),
//! TxPDO 0x1A01 = spring ADC 0x2100:1 (u16) + joint ADC 0x2100:2 (u16) + encoder 0x2100:3 (i32) +
//! sample counter 0x2100:4 (u8), both assigned by 0x1C13. The assignment can be changed in PRE-OP.

use super::{AlState, AlStatusCode, EscApplication, EscConfig, Identity, SiiConfig, SmLayout};
use crate::io::canopen::sdo::SdoAbort;
use crate::io::cia402::{Cia402State, Command, MODE_CST, cw, transition};
use sead_od::index;

/// The simulated SubDevice's identity (SII words 0x0008-0x000F and object 0x1018).
pub const IDENTITY: Identity = Identity {
    vendor_id: 0x0000_0A5E,
    product_code: 0x5EA0_0001,
    revision: 0x0001_0000,
    serial: 0x0000_2A2A,
};
/// The General category's name string (SOEM's name, ethercrab's `description()`, object 0x1008).
pub const NAME: &str = "SEA drive (sim)";
/// The order number string: what ethercrab reports as `name()` (as "EL2889" for a Beckhoff terminal).
pub const ORDER: &str = "SEAD-ESC-1";

/// The ESC of the simulated SEA drive: 2 KiB SII with 8-byte reads, 8 KiB RAM, 128-byte mailboxes,
/// DC offered.
pub fn esc_config() -> EscConfig {
    EscConfig {
        sii: SiiConfig {
            identity: IDENTITY,
            alias: 0,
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

pub const RXPDO: u16 = index::RPDO1_MAP;
pub const TXPDO_DRIVE: u16 = index::TPDO1_MAP;
pub const TXPDO_SENSOR: u16 = index::TPDO1_MAP + 1;
pub const SENSOR_OBJECT: u16 = 0x2100;

const RXPDO_MAP: [u32; 2] = [0x6040_0010, 0x6071_0010];
const TXPDO_DRIVE_MAP: [u32; 3] = [0x6041_0010, 0x6077_0010, 0x6064_0020];
const TXPDO_SENSOR_MAP: [u32; 4] = [0x2100_0110, 0x2100_0210, 0x2100_0320, 0x2100_0408];

fn map_of(pdo: u16) -> &'static [u32] {
    match pdo {
        RXPDO => &RXPDO_MAP,
        TXPDO_DRIVE => &TXPDO_DRIVE_MAP,
        TXPDO_SENSOR => &TXPDO_SENSOR_MAP,
        _ => &[],
    }
}

fn pdo_bytes(pdo: u16) -> usize {
    map_of(pdo)
        .iter()
        .map(|m| (m & 0xFF) as usize)
        .sum::<usize>()
        / 8
}

/// Values the demo exposes, readable by tests.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DemoState {
    pub controlword: u16,
    pub target_torque: i16,
    pub state: Cia402State,
    pub torque_actual: i16,
    pub position: i32,
    pub mode: i8,
    pub spring_adc: u16,
    pub joint_adc: u16,
    pub encoder: i32,
    pub counter: u8,
    pub al: AlState,
    /// Outputs dropped to safe values by the SM watchdog.
    pub watchdog_trips: u32,
    pub sync0_pulses: u64,
    pub outputs_seen: u64,
}

/// The demo application.
#[derive(Clone, Debug)]
pub struct DemoDrive {
    identity: Identity,
    name: &'static str,
    pub s: DemoState,
    rx_assign: [u16; 1],
    rx_count: u8,
    tx_assign: [u16; 2],
    tx_count: u8,
    abort_connection_option: i16,
    rated_torque_mnm: u32,
}

impl DemoDrive {
    pub fn new(identity: Identity, name: &'static str) -> Self {
        Self {
            identity,
            name,
            s: DemoState {
                controlword: 0,
                target_torque: 0,
                state: Cia402State::SwitchOnDisabled,
                torque_actual: 0,
                position: 0,
                mode: MODE_CST,
                spring_adc: 2048,
                joint_adc: 2048,
                encoder: 0,
                counter: 0,
                al: AlState::Init,
                watchdog_trips: 0,
                sync0_pulses: 0,
                outputs_seen: 0,
            },
            rx_assign: [RXPDO],
            rx_count: 1,
            tx_assign: [TXPDO_DRIVE, TXPDO_SENSOR],
            tx_count: 2,
            abort_connection_option: 1,
            rated_torque_mnm: 1000,
        }
    }

    fn statusword(&self) -> u16 {
        let mut sw = self.s.state.statusword_bits();
        if self.s.state != Cia402State::NotReadyToSwitchOn {
            sw |= crate::io::cia402::sw::VOLTAGE_ENABLED;
        }
        sw
    }

    fn value(&self, index: u16, sub: u8) -> Result<Value, SdoAbort> {
        use Value::*;
        let none = SdoAbort::NoSuchSubIndex;
        Ok(match (index, sub) {
            (index::DEVICE_TYPE, 0) => U32(0x0002_0192),
            (index::DEVICE_NAME, 0) => Str(self.name),
            (index::SOFTWARE_VERSION, 0) => Str(env!("CARGO_PKG_VERSION")),
            (index::IDENTITY, 0) => U8(4),
            (index::IDENTITY, 1) => U32(self.identity.vendor_id),
            (index::IDENTITY, 2) => U32(self.identity.product_code),
            (index::IDENTITY, 3) => U32(self.identity.revision),
            (index::IDENTITY, 4) => U32(self.identity.serial),
            (index::IDENTITY, _) => return Err(none),
            (index::SM_COMM_TYPE, 0) => U8(4),
            (index::SM_COMM_TYPE, 1..=4) => U8(sub),
            (index::SM_COMM_TYPE, _) => return Err(none),
            (index::SM2_PDO_ASSIGN, 0) => U8(self.rx_count),
            (index::SM2_PDO_ASSIGN, 1) => U16(self.rx_assign[0]),
            (index::SM2_PDO_ASSIGN, _) => return Err(none),
            (index::SM3_PDO_ASSIGN, 0) => U8(self.tx_count),
            (index::SM3_PDO_ASSIGN, 1..=2) => U16(self.tx_assign[usize::from(sub) - 1]),
            (index::SM3_PDO_ASSIGN, _) => return Err(none),
            (RXPDO | TXPDO_DRIVE | TXPDO_SENSOR, 0) => U8(map_of(index).len() as u8),
            (RXPDO | TXPDO_DRIVE | TXPDO_SENSOR, s) => {
                U32(*map_of(index).get(usize::from(s) - 1).ok_or(none)?)
            }
            (index::ABORT_CONNECTION_OPTION, 0) => I16(self.abort_connection_option),
            (index::CONTROLWORD, 0) => U16(self.s.controlword),
            (index::STATUSWORD, 0) => U16(self.statusword()),
            (index::MODES_OF_OPERATION, 0) => I8(self.s.mode),
            (index::MODES_OF_OPERATION_DISPLAY, 0) => I8(self.s.mode),
            (index::POSITION_ACTUAL, 0) => I32(self.s.position),
            (index::TARGET_TORQUE, 0) => I16(self.s.target_torque),
            (index::RATED_TORQUE, 0) => U32(self.rated_torque_mnm),
            (index::TORQUE_ACTUAL, 0) => I16(self.s.torque_actual),
            (SENSOR_OBJECT, 0) => U8(4),
            (SENSOR_OBJECT, 1) => U16(self.s.spring_adc),
            (SENSOR_OBJECT, 2) => U16(self.s.joint_adc),
            (SENSOR_OBJECT, 3) => I32(self.s.encoder),
            (SENSOR_OBJECT, 4) => U8(self.s.counter),
            (
                0x1000
                | index::DEVICE_NAME
                | index::SOFTWARE_VERSION
                | index::ABORT_CONNECTION_OPTION
                | index::CONTROLWORD
                | index::STATUSWORD
                | index::MODES_OF_OPERATION
                | index::MODES_OF_OPERATION_DISPLAY
                | index::POSITION_ACTUAL
                | index::TARGET_TORQUE,
                _,
            )
            | (index::RATED_TORQUE | index::TORQUE_ACTUAL | SENSOR_OBJECT, _) => return Err(none),
            _ => return Err(SdoAbort::NoSuchObject),
        })
    }

    fn apply_outputs(&mut self, controlword: u16, torque: i16) {
        let edge = controlword & cw::FAULT_RESET != 0 && self.s.controlword & cw::FAULT_RESET == 0;
        self.s.controlword = controlword;
        self.s.target_torque = torque;
        self.s.state = transition(self.s.state, Command::from_controlword(controlword), edge);
    }
}

enum Value {
    U8(u8),
    I8(i8),
    U16(u16),
    I16(i16),
    U32(u32),
    I32(i32),
    Str(&'static str),
}

impl Value {
    fn write_to(&self, buf: &mut [u8]) -> Result<usize, SdoAbort> {
        let bytes: &[u8] = match self {
            Value::Str(s) => s.as_bytes(),
            _ => &[],
        };
        let mut tmp = [0u8; 4];
        let b: &[u8] = match *self {
            Value::U8(v) => {
                tmp[0] = v;
                &tmp[..1]
            }
            Value::I8(v) => {
                tmp[0] = v as u8;
                &tmp[..1]
            }
            Value::U16(v) => {
                tmp[..2].copy_from_slice(&v.to_le_bytes());
                &tmp[..2]
            }
            Value::I16(v) => {
                tmp[..2].copy_from_slice(&v.to_le_bytes());
                &tmp[..2]
            }
            Value::U32(v) => {
                tmp.copy_from_slice(&v.to_le_bytes());
                &tmp
            }
            Value::I32(v) => {
                tmp.copy_from_slice(&v.to_le_bytes());
                &tmp
            }
            Value::Str(_) => bytes,
        };
        let out = buf.get_mut(..b.len()).ok_or(SdoAbort::OutOfMemory)?;
        out.copy_from_slice(b);
        Ok(b.len())
    }

    fn len(&self) -> usize {
        match self {
            Value::U8(_) | Value::I8(_) => 1,
            Value::U16(_) | Value::I16(_) => 2,
            Value::U32(_) | Value::I32(_) => 4,
            Value::Str(s) => s.len(),
        }
    }
}

fn le_u32(data: &[u8]) -> u32 {
    let mut b = [0u8; 4];
    b[..data.len().min(4)].copy_from_slice(&data[..data.len().min(4)]);
    u32::from_le_bytes(b)
}

impl EscApplication for DemoDrive {
    fn sdo_read(&mut self, index: u16, sub: u8, buf: &mut [u8]) -> Result<usize, SdoAbort> {
        self.value(index, sub)?.write_to(buf)
    }

    fn sdo_write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
        let current = self.value(index, sub)?;
        if data.len() != current.len() {
            return Err(if data.len() > current.len() {
                SdoAbort::LengthTooHigh
            } else {
                SdoAbort::LengthTooLow
            });
        }
        let v = le_u32(data);
        let pre_op = self.s.al == AlState::PreOp;
        match (index, sub) {
            (index::SM2_PDO_ASSIGN | index::SM3_PDO_ASSIGN, _) if !pre_op => {
                Err(SdoAbort::WrongDeviceState)
            }
            (index::SM2_PDO_ASSIGN, 0) if v <= 1 => {
                self.rx_count = v as u8;
                Ok(())
            }
            (index::SM2_PDO_ASSIGN, 1) if v as u16 == RXPDO => Ok(()),
            (index::SM3_PDO_ASSIGN, 0) if v <= 2 => {
                self.tx_count = v as u8;
                Ok(())
            }
            (index::SM3_PDO_ASSIGN, 1..=2) if matches!(v as u16, TXPDO_DRIVE | TXPDO_SENSOR) => {
                self.tx_assign[usize::from(sub) - 1] = v as u16;
                Ok(())
            }
            (index::SM2_PDO_ASSIGN | index::SM3_PDO_ASSIGN, _) => Err(SdoAbort::InvalidValue),
            // The mappings are fixed: rewritable only as themselves.
            (RXPDO | TXPDO_DRIVE | TXPDO_SENSOR, 0)
                if v == 0 || v as usize == map_of(index).len() =>
            {
                Ok(())
            }
            (RXPDO | TXPDO_DRIVE | TXPDO_SENSOR, s)
                if map_of(index).get(usize::from(s) - 1) == Some(&v) =>
            {
                Ok(())
            }
            (RXPDO | TXPDO_DRIVE | TXPDO_SENSOR, _) => Err(SdoAbort::NotMappable),
            (index::ABORT_CONNECTION_OPTION, 0) => {
                self.abort_connection_option = v as i16;
                Ok(())
            }
            (index::MODES_OF_OPERATION, 0) if v as i8 == MODE_CST => Ok(()),
            (index::MODES_OF_OPERATION, 0) => Err(SdoAbort::InvalidValue),
            (index::CONTROLWORD, 0) => {
                self.apply_outputs(v as u16, self.s.target_torque);
                Ok(())
            }
            (index::TARGET_TORQUE, 0) => {
                self.s.target_torque = v as i16;
                Ok(())
            }
            (index::RATED_TORQUE, 0) => {
                self.rated_torque_mnm = v;
                Ok(())
            }
            _ => Err(SdoAbort::ReadOnly),
        }
    }

    fn output_len(&self) -> usize {
        self.rx_assign[..usize::from(self.rx_count)]
            .iter()
            .map(|&p| pdo_bytes(p))
            .sum()
    }

    fn input_len(&self) -> usize {
        self.tx_assign[..usize::from(self.tx_count)]
            .iter()
            .map(|&p| pdo_bytes(p))
            .sum()
    }

    fn outputs(&mut self, pdo: &[u8], _now_ns: u64) {
        self.s.outputs_seen += 1;
        if self.rx_count == 1 && pdo.len() >= 4 {
            let controlword = u16::from_le_bytes([pdo[0], pdo[1]]);
            let torque = i16::from_le_bytes([pdo[2], pdo[3]]);
            self.apply_outputs(controlword, torque);
        }
    }

    fn inputs(&mut self, pdo: &mut [u8], _now_ns: u64) {
        let on = self.s.state == Cia402State::OperationEnabled;
        self.s.torque_actual = if on { self.s.target_torque } else { 0 };
        self.s.position = self
            .s
            .position
            .wrapping_add(i32::from(self.s.torque_actual));
        self.s.encoder = self.s.position;
        self.s.counter = self.s.counter.wrapping_add(1);
        let mut at = 0;
        for &p in &self.tx_assign[..usize::from(self.tx_count)] {
            for m in map_of(p) {
                let (index, sub) = ((m >> 16) as u16, (m >> 8) as u8);
                let mut b = [0u8; 8];
                let n = ((m & 0xFF) / 8) as usize;
                if self
                    .value(index, sub)
                    .and_then(|v| v.write_to(&mut b))
                    .is_ok()
                    && let Some(dst) = pdo.get_mut(at..at + n)
                {
                    dst.copy_from_slice(&b[..n]);
                }
                at += n;
            }
        }
    }

    fn al_state_change(&mut self, from: AlState, to: AlState) -> Result<(), AlStatusCode> {
        let _ = from;
        self.s.al = to;
        if to != AlState::Op {
            // Outputs are not valid below OP: stop the torque.
            self.s.target_torque = 0;
            if self.s.state == Cia402State::OperationEnabled {
                self.s.state = Cia402State::SwitchOnDisabled;
            }
        }
        Ok(())
    }

    fn watchdog_expired(&mut self, _now_ns: u64) {
        self.s.watchdog_trips += 1;
        self.s.target_torque = 0;
        self.s.controlword = 0;
        if self.s.state == Cia402State::OperationEnabled {
            self.s.state = Cia402State::Fault;
        }
    }

    fn sync0(&mut self, _now_ns: u64) {
        self.s.sync0_pulses += 1;
    }
}
