//! The emulated drive's object dictionary: the CiA 301 / CiA 402 objects a master uses, in a fixed table.
//!
//! Values are kept as raw little-endian bits in a `u32` (every object here is 1, 2 or 4 bytes), so reading,
//! writing and PDO packing are plain bit copies. Architecture invariant: no allocation, no IO; the table is
//! built once in `ObjectDictionary::new`.

/// CiA 402 device type: bits 0..15 the profile (402), bits 16..23 the type (2 = servo drive).
pub const DEVICE_TYPE_SERVO_402: u32 = 0x0002_0192;
/// Mode of operation "cyclic synchronous torque".
pub const MODE_CST: i8 = 10;
/// Supported drive modes (0x6502): bit 9 = cyclic synchronous torque, the only mode this drive has.
pub const SUPPORTED_MODES_CST: u32 = 1 << 9;

/// Object indices the simulator itself reads or writes.
pub mod idx {
    pub const DEVICE_TYPE: u16 = 0x1000;
    pub const ERROR_REGISTER: u16 = 0x1001;
    pub const HEARTBEAT_TIME: u16 = 0x1017;
    pub const IDENTITY: u16 = 0x1018;
    pub const RPDO1_COMM: u16 = 0x1400;
    pub const RPDO1_MAP: u16 = 0x1600;
    pub const TPDO1_COMM: u16 = 0x1800;
    pub const TPDO1_MAP: u16 = 0x1A00;
    pub const ERROR_CODE: u16 = 0x603F;
    pub const CONTROLWORD: u16 = 0x6040;
    pub const STATUSWORD: u16 = 0x6041;
    pub const QUICK_STOP_OPTION: u16 = 0x605A;
    pub const MODE: u16 = 0x6060;
    pub const MODE_DISPLAY: u16 = 0x6061;
    pub const POSITION_ACTUAL: u16 = 0x6064;
    pub const TARGET_TORQUE: u16 = 0x6071;
    pub const MAX_TORQUE: u16 = 0x6072;
    pub const RATED_CURRENT: u16 = 0x6075;
    pub const RATED_TORQUE: u16 = 0x6076;
    pub const TORQUE_ACTUAL: u16 = 0x6077;
    pub const CURRENT_ACTUAL: u16 = 0x6078;
    pub const SUPPORTED_MODES: u16 = 0x6502;
}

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
    #[error("object cannot be mapped to a PDO")]
    NotMappable,
    #[error("mapped objects exceed the PDO length")]
    PdoTooLong,
    #[error("not allowed in the present device state")]
    DeviceState,
}

impl OdError {
    /// The CiA 301 SDO abort code (table 22) for this error.
    pub fn abort_code(self) -> u32 {
        match self {
            OdError::NoObject => 0x0602_0000,
            OdError::NoSubIndex => 0x0609_0011,
            OdError::ReadOnly => 0x0601_0002,
            OdError::LengthMismatch => 0x0607_0010,
            OdError::InvalidValue => 0x0609_0030,
            OdError::ValueTooHigh => 0x0609_0031,
            OdError::ValueTooLow => 0x0609_0032,
            OdError::NotMappable => 0x0604_0041,
            OdError::PdoTooLong => 0x0604_0042,
            OdError::DeviceState => 0x0800_0022,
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
    /// May appear in a PDO mapping.
    pdo: bool,
    value: u32,
}

const fn e(index: u16, sub: u8, access: Access, size: u8, pdo: bool, value: u32) -> Entry {
    Entry {
        index,
        sub,
        access,
        size,
        pdo,
        value,
    }
}

/// A PDO mapping entry value: index << 16 | sub << 8 | length in bits.
pub const fn map_entry(index: u16, sub: u8, bits: u8) -> u32 {
    ((index as u32) << 16) | ((sub as u32) << 8) | bits as u32
}

/// Number of mapping sub-indices each PDO mapping object offers.
pub const MAP_SLOTS: u8 = 4;
const N_ENTRIES: usize = 38;

/// Drive-side values that size the dictionary's defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdDefaults {
    pub node_id: u8,
    pub heartbeat_ms: u16,
    pub rated_torque_mnm: u32,
    pub rated_current_ma: u32,
    pub max_torque_permille: u16,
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
        use idx::*;
        let id = u32::from(d.node_id);
        let entries = [
            e(DEVICE_TYPE, 0, Const, 4, false, DEVICE_TYPE_SERVO_402),
            e(ERROR_REGISTER, 0, Ro, 1, true, 0),
            e(HEARTBEAT_TIME, 0, Rw, 2, false, u32::from(d.heartbeat_ms)),
            e(IDENTITY, 0, Const, 1, false, 4),
            e(IDENTITY, 1, Const, 4, false, 0), // vendor id: none registered
            e(IDENTITY, 2, Const, 4, false, 0x5EA0_0001), // product code
            e(IDENTITY, 3, Const, 4, false, 0x0001_0000), // revision
            e(IDENTITY, 4, Const, 4, false, 0), // serial
            e(RPDO1_COMM, 0, Const, 1, false, 2),
            e(RPDO1_COMM, 1, Rw, 4, false, 0x200 + id),
            e(RPDO1_COMM, 2, Rw, 1, false, 255),
            e(RPDO1_MAP, 0, Rw, 1, false, 2),
            e(RPDO1_MAP, 1, Rw, 4, false, map_entry(CONTROLWORD, 0, 16)),
            e(RPDO1_MAP, 2, Rw, 4, false, map_entry(TARGET_TORQUE, 0, 16)),
            e(RPDO1_MAP, 3, Rw, 4, false, 0),
            e(RPDO1_MAP, 4, Rw, 4, false, 0),
            e(TPDO1_COMM, 0, Const, 1, false, 2),
            e(TPDO1_COMM, 1, Rw, 4, false, 0x180 + id),
            e(TPDO1_COMM, 2, Rw, 1, false, 1),
            e(TPDO1_MAP, 0, Rw, 1, false, 3),
            e(TPDO1_MAP, 1, Rw, 4, false, map_entry(STATUSWORD, 0, 16)),
            e(TPDO1_MAP, 2, Rw, 4, false, map_entry(TORQUE_ACTUAL, 0, 16)),
            e(
                TPDO1_MAP,
                3,
                Rw,
                4,
                false,
                map_entry(POSITION_ACTUAL, 0, 32),
            ),
            e(TPDO1_MAP, 4, Rw, 4, false, 0),
            e(ERROR_CODE, 0, Ro, 2, true, 0),
            e(CONTROLWORD, 0, Rw, 2, true, 0),
            e(STATUSWORD, 0, Ro, 2, true, 0),
            e(QUICK_STOP_OPTION, 0, Const, 2, false, 5), // slow down, stay in quick stop active
            e(MODE, 0, Rw, 1, true, 0),
            e(MODE_DISPLAY, 0, Ro, 1, true, 0),
            e(POSITION_ACTUAL, 0, Ro, 4, true, 0),
            e(TARGET_TORQUE, 0, Rw, 2, true, 0),
            e(MAX_TORQUE, 0, Rw, 2, true, u32::from(d.max_torque_permille)),
            e(RATED_CURRENT, 0, Const, 4, false, d.rated_current_ma),
            e(RATED_TORQUE, 0, Const, 4, false, d.rated_torque_mnm),
            e(TORQUE_ACTUAL, 0, Ro, 2, true, 0),
            e(CURRENT_ACTUAL, 0, Ro, 2, true, 0),
            e(SUPPORTED_MODES, 0, Const, 4, false, SUPPORTED_MODES_CST),
        ];
        Self {
            node_id: d.node_id,
            entries,
        }
    }

    fn find(&self, index: u16, sub: u8) -> Result<usize, OdError> {
        let mut object_seen = false;
        for (i, en) in self.entries.iter().enumerate() {
            if en.index == index {
                object_seen = true;
                if en.sub == sub {
                    return Ok(i);
                }
            }
        }
        Err(if object_seen {
            OdError::NoSubIndex
        } else {
            OdError::NoObject
        })
    }

    /// Size in bytes of an object, or why there is none.
    pub fn size_of(&self, index: u16, sub: u8) -> Result<u8, OdError> {
        Ok(self.entries[self.find(index, sub)?].size)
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
            idx::MODE => {
                // 0 = no mode; the drive runs cyclic synchronous torque only.
                let mode = value as u8 as i8;
                if mode != 0 && mode != MODE_CST {
                    return Err(OdError::InvalidValue);
                }
            }
            idx::MAX_TORQUE if value == 0 => return Err(OdError::ValueTooLow),
            idx::RPDO1_COMM | idx::TPDO1_COMM | idx::RPDO1_MAP | idx::TPDO1_MAP
                if !pre_operational =>
            {
                return Err(OdError::DeviceState);
            }
            idx::RPDO1_COMM | idx::TPDO1_COMM if sub == 1 => {
                // The COB-ID may be switched on/off (bit 31) but stays on the id this drive uses.
                let base = if index == idx::RPDO1_COMM {
                    0x200
                } else {
                    0x180
                };
                if value & 0x7FF != base + u32::from(self.node_id) || value & 0x3FFF_F800 != 0 {
                    return Err(OdError::InvalidValue);
                }
            }
            idx::RPDO1_MAP | idx::TPDO1_MAP => self.check_mapping(index, sub, value)?,
            _ => {}
        }
        Ok(())
    }

    fn check_mapping(&self, index: u16, sub: u8, value: u32) -> Result<(), OdError> {
        if sub == 0 {
            if value > u32::from(MAP_SLOTS) {
                return Err(OdError::ValueTooHigh);
            }
            let mut bits = 0u32;
            for s in 1..=value as u8 {
                let m = self.get(index, s);
                self.check_mapped_object(index, m)?;
                bits += m & 0xFF;
            }
            if bits > 64 {
                return Err(OdError::PdoTooLong);
            }
            return Ok(());
        }
        // CiA 301: an entry may only change while the mapping is switched off (sub 0 = 0).
        if self.get(index, 0) != 0 {
            return Err(OdError::DeviceState);
        }
        if value != 0 {
            self.check_mapped_object(index, value)?;
        }
        Ok(())
    }

    fn check_mapped_object(&self, map_index: u16, m: u32) -> Result<(), OdError> {
        let (obj, sub, bits) = ((m >> 16) as u16, (m >> 8) as u8, m as u8);
        let i = self.find(obj, sub).map_err(|_| OdError::NotMappable)?;
        let en = &self.entries[i];
        // An RPDO writes its objects, so they must be writable.
        let writable = en.access == Access::Rw;
        if !en.pdo || u32::from(bits) != u32::from(en.size) * 8 {
            return Err(OdError::NotMappable);
        }
        if map_index == idx::RPDO1_MAP && !writable {
            return Err(OdError::NotMappable);
        }
        Ok(())
    }

    /// Pack the objects mapped by `map_index` into PDO data; returns the length in bytes.
    pub fn pack_pdo(&self, map_index: u16, out: &mut [u8; 8]) -> usize {
        let mut at = 0usize;
        for s in 1..=self.get(map_index, 0).min(u32::from(MAP_SLOTS)) as u8 {
            let m = self.get(map_index, s);
            let n = usize::from(m as u8 / 8);
            if at + n > 8 {
                break;
            }
            let v = self.get((m >> 16) as u16, (m >> 8) as u8).to_le_bytes();
            out[at..at + n].copy_from_slice(&v[..n]);
            at += n;
        }
        at
    }

    /// Unpack received PDO data into the objects mapped by `map_index`. A PDO shorter than its mapping is
    /// rejected whole (CiA 301 says so), and `false` is returned.
    pub fn unpack_pdo(&mut self, map_index: u16, data: &[u8]) -> bool {
        let n_maps = self.get(map_index, 0).min(u32::from(MAP_SLOTS)) as u8;
        let total: usize = (1..=n_maps)
            .map(|s| usize::from(self.get(map_index, s) as u8 / 8))
            .sum();
        if data.len() < total {
            return false;
        }
        let mut at = 0usize;
        for s in 1..=n_maps {
            let m = self.get(map_index, s);
            let n = usize::from(m as u8 / 8);
            let mut raw = [0u8; 4];
            raw[..n].copy_from_slice(&data[at..at + n]);
            self.set((m >> 16) as u16, (m >> 8) as u8, u32::from_le_bytes(raw));
            at += n;
        }
        true
    }
}

fn size_mask(size: u8) -> u32 {
    match size {
        1 => 0xFF,
        2 => 0xFFFF,
        _ => 0xFFFF_FFFF,
    }
}
