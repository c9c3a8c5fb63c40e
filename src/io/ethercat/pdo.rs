//! 1 kHz path. The drive's process data as sead maps it (sans-IO, fixed layout, checked lengths):
//! outputs RxPDO 0x1600 = controlword 0x6040 (u16) + target torque 0x6071 (i16, per mille of 0x6076);
//! inputs TxPDO 0x1A00 = statusword 0x6041 (u16) + torque actual 0x6077 (i16) + position actual 0x6064
//! (i32), then the sensor board's TxPDO 0x1A01 = spring ADC (u16) + joint ADC (u16) + encoder (i32) +
//! sample counter (u8). Little-endian, as EtherCAT is.

use crate::io::sensor::RawSample;

/// Bytes of the outputs (RxPDO 0x1600).
pub const OUTPUT_BYTES: usize = 4;
/// Bytes of the inputs (TxPDO 0x1A00 + 0x1A01).
pub const INPUT_BYTES: usize = 17;

/// Why a process-data image did not fit the mapping.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PdoError {
    #[error("inputs are {got} bytes, the mapping needs {need}")]
    InputsShort { got: usize, need: usize },
    #[error("outputs are {got} bytes, the mapping needs {need}")]
    OutputsShort { got: usize, need: usize },
}

/// What the drive sends every cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Inputs {
    pub statusword: u16,
    /// Per mille of the rated torque 0x6076.
    pub torque_actual: i16,
    pub position_actual: i32,
    pub sensor: RawSample,
}

/// What the drive gets every cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Outputs {
    pub controlword: u16,
    /// Per mille of the rated torque 0x6076.
    pub target_torque: i16,
}

fn u16_at(b: &[u8; INPUT_BYTES], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn i32_at(b: &[u8; INPUT_BYTES], at: usize) -> i32 {
    i32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

impl Inputs {
    /// The first [`INPUT_BYTES`] of the SubDevice's inputs; more are ignored.
    pub fn decode(bytes: &[u8]) -> Result<Self, PdoError> {
        let b: &[u8; INPUT_BYTES] = bytes
            .get(..INPUT_BYTES)
            .and_then(|s| s.try_into().ok())
            .ok_or(PdoError::InputsShort {
                got: bytes.len(),
                need: INPUT_BYTES,
            })?;
        Ok(Self {
            statusword: u16_at(b, 0),
            torque_actual: u16_at(b, 2) as i16,
            position_actual: i32_at(b, 4),
            sensor: RawSample {
                spring_adc: u16_at(b, 8),
                joint_adc: u16_at(b, 10),
                encoder_counts: i32_at(b, 12),
                counter: b[16],
            },
        })
    }

    /// The drive's side (tests, simulators).
    pub fn encode(&self, out: &mut [u8]) -> Result<(), PdoError> {
        let got = out.len();
        let o = out.get_mut(..INPUT_BYTES).ok_or(PdoError::InputsShort {
            got,
            need: INPUT_BYTES,
        })?;
        o[0..2].copy_from_slice(&self.statusword.to_le_bytes());
        o[2..4].copy_from_slice(&self.torque_actual.to_le_bytes());
        o[4..8].copy_from_slice(&self.position_actual.to_le_bytes());
        o[8..10].copy_from_slice(&self.sensor.spring_adc.to_le_bytes());
        o[10..12].copy_from_slice(&self.sensor.joint_adc.to_le_bytes());
        o[12..16].copy_from_slice(&self.sensor.encoder_counts.to_le_bytes());
        o[16] = self.sensor.counter;
        Ok(())
    }
}

impl Outputs {
    /// Into the first [`OUTPUT_BYTES`] of the SubDevice's outputs.
    pub fn encode(&self, out: &mut [u8]) -> Result<(), PdoError> {
        let got = out.len();
        let o = out.get_mut(..OUTPUT_BYTES).ok_or(PdoError::OutputsShort {
            got,
            need: OUTPUT_BYTES,
        })?;
        o[0..2].copy_from_slice(&self.controlword.to_le_bytes());
        o[2..4].copy_from_slice(&self.target_torque.to_le_bytes());
        Ok(())
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, PdoError> {
        match bytes {
            [c0, c1, t0, t1, ..] => Ok(Self {
                controlword: u16::from_le_bytes([*c0, *c1]),
                target_torque: i16::from_le_bytes([*t0, *t1]),
            }),
            _ => Err(PdoError::OutputsShort {
                got: bytes.len(),
                need: OUTPUT_BYTES,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_refuses_short_images() {
        let i = Inputs {
            statusword: 0x0237,
            torque_actual: -250,
            position_actual: -123_456,
            sensor: RawSample {
                encoder_counts: 77_000,
                spring_adc: 2100,
                joint_adc: 1900,
                counter: 201,
            },
        };
        let mut b = [0u8; INPUT_BYTES + 3];
        i.encode(&mut b).unwrap();
        assert_eq!(Inputs::decode(&b), Ok(i));
        assert_eq!(
            Inputs::decode(&b[..16]),
            Err(PdoError::InputsShort { got: 16, need: 17 })
        );
        let o = Outputs {
            controlword: 0x000F,
            target_torque: -1000,
        };
        let mut b = [0u8; OUTPUT_BYTES];
        o.encode(&mut b).unwrap();
        assert_eq!(b, [0x0F, 0, 0x18, 0xFC]);
        assert_eq!(Outputs::decode(&b), Ok(o));
        assert!(o.encode(&mut [0u8; 3]).is_err());
        assert!(Outputs::decode(&[0u8; 2]).is_err());
    }
}
