//! 1 kHz path. Emergency (EMCY) frames, 0x080 + node id: error code u16 LE, error register u8, 5 manufacturer
//! bytes.

use super::{NodeId, WrongLength, cob, need_len, std_frame};
use crate::io::can::CanFrame;

/// One emergency message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Emcy {
    /// CiA 301 / 402 error code (0x0000 = error reset or no error).
    pub code: u16,
    /// Error register 0x1001.
    pub register: u8,
    pub manufacturer: [u8; 5],
}

impl Emcy {
    /// The drive reports that its errors have cleared.
    pub fn is_reset(&self) -> bool {
        self.code == 0
    }

    /// The broad class of the error code (its upper byte), as CiA 301 Table 21 names it.
    pub fn class(&self) -> EmcyClass {
        match self.code >> 8 {
            0x00 => EmcyClass::NoError,
            0x10 => EmcyClass::Generic,
            0x20..=0x2F => EmcyClass::Current,
            0x30..=0x3F => EmcyClass::Voltage,
            0x40..=0x4F => EmcyClass::Temperature,
            0x50..=0x5F => EmcyClass::DeviceHardware,
            0x60..=0x6F => EmcyClass::DeviceSoftware,
            0x70..=0x7F => EmcyClass::AdditionalModules,
            0x80..=0x8F => EmcyClass::Monitoring,
            0x90..=0x9F => EmcyClass::External,
            0xF0..=0xFF => EmcyClass::AdditionalFunctions,
            _ => EmcyClass::DeviceSpecific,
        }
    }

    pub fn encode(&self, node: NodeId) -> CanFrame {
        let c = self.code.to_le_bytes();
        let m = self.manufacturer;
        std_frame(
            node.cob_id(cob::EMCY),
            &[c[0], c[1], self.register, m[0], m[1], m[2], m[3], m[4]],
        )
    }

    /// Decodes an EMCY frame (the caller has matched the id).
    pub fn decode(frame: &CanFrame) -> Result<Self, WrongLength> {
        need_len(frame, "EMCY", 8)?;
        let d = frame.data();
        Ok(Self {
            code: u16::from_le_bytes([d[0], d[1]]),
            register: d[2],
            manufacturer: [d[3], d[4], d[5], d[6], d[7]],
        })
    }
}

/// Error-code classes of CiA 301.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EmcyClass {
    NoError,
    Generic,
    Current,
    Voltage,
    Temperature,
    DeviceHardware,
    DeviceSoftware,
    AdditionalModules,
    Monitoring,
    External,
    AdditionalFunctions,
    DeviceSpecific,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn emcy_layout_and_class() {
        let e = Emcy {
            code: 0x2310,
            register: 0x03,
            manufacturer: [1, 2, 3, 4, 5],
        };
        let f = e.encode(NodeId::default());
        assert_eq!(f.id(), 0x081);
        assert_eq!(f.data(), &[0x10, 0x23, 0x03, 1, 2, 3, 4, 5]);
        assert_eq!(Emcy::decode(&f), Ok(e));
        assert_eq!(e.class(), EmcyClass::Current);
        assert!(!e.is_reset());
        let short = CanFrame::new(0x081, &[0, 0]).unwrap();
        assert!(Emcy::decode(&short).is_err());
    }
}
