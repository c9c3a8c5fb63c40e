//! The emulated drive's object dictionary: the CiA 301 / CiA 402 objects a master uses, in a fixed table.
//!
//! Values are kept as raw little-endian bits in a `u32` (every object here is 1, 2 or 4 bytes), so reading,
//! writing and PDO packing are plain bit copies. Architecture invariant: no allocation, no IO; the table is
//! built once in `ObjectDictionary::new`.

use crate::io::canopen::pdo::{MappingEntry, RPDO1_MAPPING, TPDO1_MAPPING};
use crate::io::canopen::sdo::SdoAbort;
use sead_od::index;

/// CiA 402 device type: bits 0..15 the profile (402), bits 16..23 the type (2 = servo drive).
pub const DEVICE_TYPE_SERVO_402: u32 = 0x0002_0192;
pub use crate::io::cia402::MODE_CST;
/// Supported drive modes (0x6502): bit 9 = cyclic synchronous torque, the only mode this drive has.
pub const SUPPORTED_MODES_CST: u32 = 1 << 9;

/// The simulated drive's 0x1018:1 vendor id: none registered (what `enable_on_start` recognises).
pub const VENDOR_ID: u32 = 0;
/// The simulated drive's 0x1018:2 product code.
pub const PRODUCT_CODE: u32 = 0x5EA0_0001;

/// Who may touch an object over SDO. `Ro` objects change inside the drive (statusword, actual values);
/// `Const` ones never change.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    Ro,
    Const,
    Rw,
}

/// Why an object access failed; each maps to one CiA 301 SDO abort code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum OdError {
    #[error("object does not exist")]
    NoObject,
    #[error("sub-index does not exist")]
    NoSubIndex,
    #[error("object is read-only")]
    ReadOnly,
    #[error("data length does not match the object")]
    LengthMismatch,
    #[error("value out of range")]
    InvalidValue,
    #[error("value too high")]
    ValueTooHigh,
    #[error("value too low")]
    ValueTooLow,
    #[error("this drive's PDO mapping is fixed; the object cannot be mapped there")]
    NotMappable,
    #[error("not allowed in the present device state")]
    DeviceState,
}

impl From<OdError> for SdoAbort {
    fn from(e: OdError) -> Self {
        match e {
            OdError::NoObject => SdoAbort::NoSuchObject,
            OdError::NoSubIndex => SdoAbort::NoSuchSubIndex,
            OdError::ReadOnly => SdoAbort::ReadOnly,
            OdError::LengthMismatch => SdoAbort::LengthMismatch,
            OdError::InvalidValue => SdoAbort::InvalidValue,
            OdError::ValueTooHigh => SdoAbort::ValueTooHigh,
            OdError::ValueTooLow => SdoAbort::ValueTooLow,
            OdError::NotMappable => SdoAbort::NotMappable,
            OdError::DeviceState => SdoAbort::WrongDeviceState,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    index: u16,
    sub: u8,
    access: Access,
    /// Size in bytes: 1, 2 or 4.
    size: u8,
    value: u32,
}

const fn e(index: u16, sub: u8, access: Access, size: u8, value: u32) -> Entry {
    Entry {
        index,
        sub,
        access,
        size,
        value,
    }
}

/// Number of mapping sub-indices each PDO mapping object offers.
pub const MAP_SLOTS: u8 = 4;
const N_ENTRIES: usize = 44;

/// Drive-side values that size the dictionary's defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdDefaults {
    pub node_id: u8,
    pub heartbeat_ms: u16,
    pub rated_torque_mnm: u32,
    pub rated_current_ma: u32,
    pub max_torque_permille: u16,
    pub max_current_permille: u16,
}

/// 0x6007 abort connection option code (CiA 402): what the drive does when it loses its master (consumer
/// heartbeat timeout, bus-off).
pub mod abort_connection {
    pub const NO_ACTION: i16 = 0;
    pub const FAULT: i16 = 1;
    pub const DISABLE_VOLTAGE: i16 = 2;
    pub const QUICK_STOP: i16 = 3;
    /// CiA 402's default.
    pub const DEFAULT: i16 = FAULT;
}

/// 0x605A quick stop option codes this drive has (CiA 402): 0 disable drive function (torque off at once);
/// 1 / 2 slow down on the slow-down / quick-stop ramp, then switch on disabled; 5 / 6 the same ramps, then
/// stay in quick stop active. In torque mode both ramps are the torque slope 0x6087. 3, 4, 7 and 8 (current
/// and voltage limit) are not supported.
pub const QUICK_STOP_OPTIONS: [i16; 5] = [0, 1, 2, 5, 6];
pub const QUICK_STOP_OPTION_DEFAULT: i16 = 5;
/// 0x605E fault reaction option codes this drive has: 0 disable drive function (torque off at once), 1 / 2
/// slow down on the torque slope 0x6087, then fault. 3 and 4 are not supported.
pub const FAULT_REACTION_OPTIONS: [i16; 3] = [0, 1, 2];
pub const FAULT_REACTION_OPTION_DEFAULT: i16 = 0;
/// 0x6087 torque slope at power-up (per mille of rated torque per second): the drive's own torque limit
/// (2760 ‰ with the defaults) ramps to zero in 0.138 s.
pub const TORQUE_SLOPE_DEFAULT: u32 = 20_000;

/// Splits a 0x1016 consumer heartbeat entry into (producer node id, time ms); bits 24..31 are reserved.
pub fn consumer_entry(value: u32) -> (u8, u16) {
    ((value >> 16) as u8, value as u16)
}

/// The dictionary: a fixed table sorted by (index, sub).
#[derive(Clone, Debug)]
pub struct ObjectDictionary {
    node_id: u8,
    entries: [Entry; N_ENTRIES],
}

impl ObjectDictionary {
    pub fn new(d: &OdDefaults) -> Self {
        use Access::*;
        use index::*;
        let id = u32::from(d.node_id);
        let entries = [
            e(DEVICE_TYPE, 0, Const, 4, DEVICE_TYPE_SERVO_402),
            e(ERROR_REGISTER, 0, Ro, 1, 0),
            e(CONSUMER_HEARTBEAT, 0, Const, 1, 1),
            e(CONSUMER_HEARTBEAT, 1, Rw, 4, 0), // off until the master configures it
            e(PRODUCER_HEARTBEAT, 0, Rw, 2, u32::from(d.heartbeat_ms)),
            e(IDENTITY, 0, Const, 1, 4),
            e(IDENTITY, 1, Const, 4, VENDOR_ID),
            e(IDENTITY, 2, Const, 4, PRODUCT_CODE),
            e(IDENTITY, 3, Const, 4, 0x0001_0000), // revision
            e(IDENTITY, 4, Const, 4, 0),           // serial
            e(RPDO1_COMM, 0, Const, 1, 2),
            e(RPDO1_COMM, 1, Rw, 4, 0x200 + id),
            e(RPDO1_COMM, 2, Rw, 1, 255), // asynchronous: applied on receipt
            e(RPDO1_MAP, 0, Rw, 1, 2),
            e(RPDO1_MAP, 1, Rw, 4, RPDO1_MAPPING[0].raw()),
            e(RPDO1_MAP, 2, Rw, 4, RPDO1_MAPPING[1].raw()),
            e(RPDO1_MAP, 3, Rw, 4, 0),
            e(RPDO1_MAP, 4, Rw, 4, 0),
            e(TPDO1_COMM, 0, Const, 1, 2),
            e(TPDO1_COMM, 1, Rw, 4, 0x180 + id),
            e(TPDO1_COMM, 2, Rw, 1, 1),
            e(TPDO1_MAP, 0, Rw, 1, 3),
            e(TPDO1_MAP, 1, Rw, 4, TPDO1_MAPPING[0].raw()),
            e(TPDO1_MAP, 2, Rw, 4, TPDO1_MAPPING[1].raw()),
            e(TPDO1_MAP, 3, Rw, 4, TPDO1_MAPPING[2].raw()),
            e(TPDO1_MAP, 4, Rw, 4, 0),
            e(
                ABORT_CONNECTION_OPTION,
                0,
                Rw,
                2,
                abort_connection::DEFAULT as u16 as u32,
            ),
            e(ERROR_CODE, 0, Ro, 2, 0),
            e(CONTROLWORD, 0, Rw, 2, 0),
            e(STATUSWORD, 0, Ro, 2, 0),
            e(
                QUICK_STOP_OPTION,
                0,
                Rw,
                2,
                QUICK_STOP_OPTION_DEFAULT as u16 as u32,
            ),
            e(
                FAULT_REACTION_OPTION,
                0,
                Rw,
                2,
                FAULT_REACTION_OPTION_DEFAULT as u16 as u32,
            ),
            e(MODES_OF_OPERATION, 0, Rw, 1, 0),
            e(MODES_OF_OPERATION_DISPLAY, 0, Ro, 1, 0),
            e(POSITION_ACTUAL, 0, Ro, 4, 0),
            e(TARGET_TORQUE, 0, Rw, 2, 0),
            e(MAX_TORQUE, 0, Rw, 2, u32::from(d.max_torque_permille)),
            e(MAX_CURRENT, 0, Rw, 2, u32::from(d.max_current_permille)),
            e(RATED_CURRENT, 0, Const, 4, d.rated_current_ma),
            e(RATED_TORQUE, 0, Const, 4, d.rated_torque_mnm),
            e(TORQUE_ACTUAL, 0, Ro, 2, 0),
            e(CURRENT_ACTUAL, 0, Ro, 2, 0),
            e(TORQUE_SLOPE, 0, Rw, 4, TORQUE_SLOPE_DEFAULT),
            e(SUPPORTED_MODES, 0, Const, 4, SUPPORTED_MODES_CST),
        ];
        Self {
            node_id: d.node_id,
            entries,
        }
    }

    /// Binary search of the sorted table (the drive looks objects up several times a cycle).
    fn find(&self, index: u16, sub: u8) -> Result<usize, OdError> {
        let key = (index, sub);
        self.entries
            .binary_search_by(|en| (en.index, en.sub).cmp(&key))
            .map_err(|at| {
                // Where the key would go: a neighbour with the same index means the object exists.
                let object_seen = [at.checked_sub(1), Some(at)]
                    .into_iter()
                    .flatten()
                    .any(|i| self.entries.get(i).is_some_and(|en| en.index == index));
                if object_seen {
                    OdError::NoSubIndex
                } else {
                    OdError::NoObject
                }
            })
    }

    /// Raw value bits (little-endian in the low `size` bytes) for an SDO upload.
    pub fn read(&self, index: u16, sub: u8) -> Result<(u32, u8), OdError> {
        let en = &self.entries[self.find(index, sub)?];
        Ok((en.value, en.size))
    }

    /// The raw value of an object the drive itself owns; 0 for an object that does not exist (never the case
    /// for the `idx` constants, which the table always holds).
    pub fn get(&self, index: u16, sub: u8) -> u32 {
        self.find(index, sub).map_or(0, |i| self.entries[i].value)
    }

    /// Set a value from inside the drive, whatever the SDO access rights.
    pub fn set(&mut self, index: u16, sub: u8, value: u32) {
        if let Ok(i) = self.find(index, sub) {
            let en = &mut self.entries[i];
            en.value = value & size_mask(en.size);
        }
    }

    /// An SDO download: checks access, length and the object's own value rules. `pre_operational` is the
    /// NMT state, which PDO parameters require for a change.
    pub fn write(
        &mut self,
        index: u16,
        sub: u8,
        data: &[u8],
        pre_operational: bool,
    ) -> Result<(), OdError> {
        let i = self.find(index, sub)?;
        let en = self.entries[i];
        if en.access != Access::Rw {
            return Err(OdError::ReadOnly);
        }
        if data.len() != usize::from(en.size) {
            return Err(OdError::LengthMismatch);
        }
        let mut raw = [0u8; 4];
        raw[..data.len()].copy_from_slice(data);
        let value = u32::from_le_bytes(raw);
        self.check_value(index, sub, value, pre_operational)?;
        self.entries[i].value = value;
        Ok(())
    }

    fn check_value(
        &self,
        index: u16,
        sub: u8,
        value: u32,
        pre_operational: bool,
    ) -> Result<(), OdError> {
        match index {
            index::MODES_OF_OPERATION => {
                // 0 = no mode; the drive runs cyclic synchronous torque only.
                let mode = value as u8 as i8;
                if mode != 0 && mode != MODE_CST {
                    return Err(OdError::InvalidValue);
                }
            }
            index::MAX_TORQUE | index::MAX_CURRENT | index::TORQUE_SLOPE if value == 0 => {
                return Err(OdError::ValueTooLow);
            }
            index::CONSUMER_HEARTBEAT => {
                // Bits 24..31 are reserved; a monitored producer needs a valid node id.
                let (node, time_ms) = consumer_entry(value);
                if value >> 24 != 0 || node > 127 || (time_ms != 0 && node == 0) {
                    return Err(OdError::InvalidValue);
                }
            }
            index::ABORT_CONNECTION_OPTION => {
                // Negative codes are manufacturer-specific: this drive has none.
                option_in(value, &[0, 1, 2, 3], 3)?;
            }
            index::QUICK_STOP_OPTION => option_in(value, &QUICK_STOP_OPTIONS, 8)?,
            index::FAULT_REACTION_OPTION => option_in(value, &FAULT_REACTION_OPTIONS, 4)?,
            index::RPDO1_COMM | index::TPDO1_COMM | index::RPDO1_MAP | index::TPDO1_MAP
                if !pre_operational =>
            {
                return Err(OdError::DeviceState);
            }
            index::RPDO1_COMM | index::TPDO1_COMM if sub == 1 => {
                // The COB-ID may be switched on/off (bit 31) but stays on the id this drive uses.
                let base = if index == index::RPDO1_COMM {
                    0x200
                } else {
                    0x180
                };
                if value & 0x7FF != base + u32::from(self.node_id) || value & 0x3FFF_F800 != 0 {
                    return Err(OdError::InvalidValue);
                }
            }
            index::RPDO1_MAP | index::TPDO1_MAP => self.check_mapping(index, sub, value)?,
            _ => {}
        }
        Ok(())
    }

    /// This drive has one fixed mapping per PDO (the one `bus::canopen::pdo` names). A master may rewrite it
    /// the CiA 301 way (sub 0 = 0, entries, sub 0 = n) as long as it writes that mapping, or switch the PDO off
    /// with sub 0 = 0.
    fn check_mapping(&self, index: u16, sub: u8, value: u32) -> Result<(), OdError> {
        let fixed: &[MappingEntry] = if index == index::RPDO1_MAP {
            &RPDO1_MAPPING
        } else {
            &TPDO1_MAPPING
        };
        if sub == 0 {
            if value > u32::from(MAP_SLOTS) {
                return Err(OdError::ValueTooHigh);
            }
            let n = value as usize;
            if n != 0 && n != fixed.len() {
                return Err(OdError::InvalidValue);
            }
            let entries_match = (1..=n).all(|s| self.get(index, s as u8) == fixed[s - 1].raw());
            return if entries_match {
                Ok(())
            } else {
                Err(OdError::NotMappable)
            };
        }
        // CiA 301: an entry may only change while the mapping is switched off (sub 0 = 0).
        if self.get(index, 0) != 0 {
            return Err(OdError::DeviceState);
        }
        match fixed.get(usize::from(sub) - 1) {
            _ if value == 0 => Ok(()),
            Some(m) if m.raw() == value => Ok(()),
            _ => Err(OdError::NotMappable),
        }
    }

    /// Whether a PDO is on: its COB-ID valid (bit 31 clear) and its mapping enabled.
    pub fn pdo_enabled(&self, comm_index: u16, map_index: u16) -> bool {
        self.get(comm_index, 1) & (1 << 31) == 0 && self.get(map_index, 0) != 0
    }

    /// Put the communication objects (0x1000..=0x1FFF) back to their defaults (NMT reset communication),
    /// or all objects (reset node).
    pub fn reset(&mut self, defaults: &OdDefaults, communication_only: bool) {
        let fresh = Self::new(defaults);
        for (en, f) in self.entries.iter_mut().zip(fresh.entries.iter()) {
            if !communication_only || (0x1000..=0x1FFF).contains(&en.index) {
                en.value = f.value;
            }
        }
    }
}

/// An INTEGER16 option code: negative (manufacturer-specific) is too low, above the profile's last code too
/// high, a profile code this drive lacks out of range.
fn option_in(value: u32, supported: &[i16], last: i16) -> Result<(), OdError> {
    let code = value as u16 as i16;
    if code < 0 {
        Err(OdError::ValueTooLow)
    } else if code > last {
        Err(OdError::ValueTooHigh)
    } else if supported.contains(&code) {
        Ok(())
    } else {
        Err(OdError::InvalidValue)
    }
}

fn size_mask(size: u8) -> u32 {
    match size {
        1 => 0xFF,
        2 => 0xFFFF,
        _ => 0xFFFF_FFFF,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn od() -> ObjectDictionary {
        ObjectDictionary::new(&OdDefaults {
            node_id: 1,
            heartbeat_ms: 100,
            rated_torque_mnm: 50,
            rated_current_ma: 1812,
            max_torque_permille: 2760,
            max_current_permille: 2760,
        })
    }

    #[test]
    fn the_table_is_sorted_and_lookups_tell_missing_objects_from_missing_subs() {
        let d = od();
        assert!(
            d.entries
                .windows(2)
                .all(|w| (w[0].index, w[0].sub) < (w[1].index, w[1].sub)),
            "entries must be strictly sorted by (index, sub) for the binary search"
        );
        for (i, en) in d.entries.iter().enumerate() {
            assert_eq!(d.find(en.index, en.sub), Ok(i));
        }
        assert_eq!(d.find(0x0FFF, 0), Err(OdError::NoObject));
        assert_eq!(d.find(0x1017, 1), Err(OdError::NoSubIndex));
        assert_eq!(d.find(0x1018, 5), Err(OdError::NoSubIndex));
        assert_eq!(d.find(0x1016, 2), Err(OdError::NoSubIndex));
        assert_eq!(d.find(0x2000, 0), Err(OdError::NoObject));
        assert_eq!(d.find(0x6502, 1), Err(OdError::NoSubIndex));
        assert_eq!(d.find(0xFFFF, 0xFF), Err(OdError::NoObject));
    }
}
