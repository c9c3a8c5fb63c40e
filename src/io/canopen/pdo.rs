//! 1 kHz path. The two process-data objects the daemon maps (fixed layout, verified over SDO at start-up):
//! TPDO1 0x180 + id, drive → master on each SYNC: statusword 0x6041 u16, torque actual 0x6077 i16 (‰ of rated
//! torque), position actual 0x6064 i32 (counts). RPDO1 0x200 + id, master → drive: controlword 0x6040 u16,
//! target torque 0x6071 i16 (‰ of rated torque 0x6076).

use super::{NodeId, WrongLength, cob, need_len, std_frame};
use crate::io::can::CanFrame;
use sead_od::index;

/// One mapped object: index, sub-index, length in bits; the value of a PDO mapping entry 0x1600/0x1A00:n.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MappingEntry {
    pub index: u16,
    pub sub: u8,
    pub bits: u8,
}

impl MappingEntry {
    pub const fn new(index: u16, sub: u8, bits: u8) -> Self {
        Self { index, sub, bits }
    }

    /// The u32 written to a mapping sub-index: index << 16 | sub << 8 | bits.
    pub const fn raw(self) -> u32 {
        (self.index as u32) << 16 | (self.sub as u32) << 8 | self.bits as u32
    }

    pub const fn from_raw(raw: u32) -> Self {
        Self {
            index: (raw >> 16) as u16,
            sub: (raw >> 8) as u8,
            bits: raw as u8,
        }
    }
}

/// TPDO1 mapping 0x1A00:1..=3.
pub const TPDO1_MAPPING: [MappingEntry; 3] = [
    MappingEntry::new(index::STATUSWORD, 0, 16),
    MappingEntry::new(index::TORQUE_ACTUAL, 0, 16),
    MappingEntry::new(index::POSITION_ACTUAL, 0, 32),
];

/// RPDO1 mapping 0x1600:1..=2.
pub const RPDO1_MAPPING: [MappingEntry; 2] = [
    MappingEntry::new(index::CONTROLWORD, 0, 16),
    MappingEntry::new(index::TARGET_TORQUE, 0, 16),
];

/// Transmission type 1: the PDO is sent (TPDO) or applied (RPDO) on every SYNC.
pub const TRANSMISSION_SYNC_EVERY: u8 = 1;

/// Drive → master process data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Tpdo1 {
    pub statusword: u16,
    /// Per mille of the motor rated torque.
    pub torque_actual: i16,
    /// Encoder counts.
    pub position_actual: i32,
}

impl Tpdo1 {
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let s = self.statusword.to_le_bytes();
        let t = self.torque_actual.to_le_bytes();
        let p = self.position_actual.to_le_bytes();
        std_frame(
            node.cob_id(cob::TPDO1),
            &[s[0], s[1], t[0], t[1], p[0], p[1], p[2], p[3]],
        )
    }

    pub fn decode(frame: &CanFrame) -> Result<Self, WrongLength> {
        need_len(frame, "TPDO1", 8)?;
        let d = frame.data();
        Ok(Self {
            statusword: u16::from_le_bytes([d[0], d[1]]),
            torque_actual: i16::from_le_bytes([d[2], d[3]]),
            position_actual: i32::from_le_bytes([d[4], d[5], d[6], d[7]]),
        })
    }
}

/// Master → drive process data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Rpdo1 {
    pub controlword: u16,
    /// Per mille of the motor rated torque.
    pub target_torque: i16,
}

impl Rpdo1 {
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let c = self.controlword.to_le_bytes();
        let t = self.target_torque.to_le_bytes();
        std_frame(node.cob_id(cob::RPDO1), &[c[0], c[1], t[0], t[1]])
    }

    pub fn decode(frame: &CanFrame) -> Result<Self, WrongLength> {
        need_len(frame, "RPDO1", 4)?;
        let d = frame.data();
        Ok(Self {
            controlword: u16::from_le_bytes([d[0], d[1]]),
            target_torque: i16::from_le_bytes([d[2], d[3]]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pdo_layouts() {
        let n = NodeId::default();
        let t = Tpdo1 {
            statusword: 0x0637,
            torque_actual: -5,
            position_actual: 0x0102_0304,
        };
        let f = t.encode(n);
        assert_eq!(f.id(), 0x181);
        assert_eq!(f.data(), &[0x37, 0x06, 0xFB, 0xFF, 4, 3, 2, 1]);
        assert_eq!(Tpdo1::decode(&f), Ok(t));
        let r = Rpdo1 {
            controlword: 0x000F,
            target_torque: 250,
        };
        let f = r.encode(n);
        assert_eq!((f.id(), f.data()), (0x201, &[0x0F, 0, 0xFA, 0][..]));
        assert_eq!(Rpdo1::decode(&f), Ok(r));
        assert_eq!(MappingEntry::new(0x6041, 0, 16).raw(), 0x6041_0010);
        assert_eq!(MappingEntry::from_raw(0x6064_0020), TPDO1_MAPPING[2]);
    }
}
