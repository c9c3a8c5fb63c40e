//! 0x6502 supported drive modes, CiA 402 bit numbering (bit n is mode n+1; bit 4 is reserved).

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Mode {
    ProfilePosition = 1,
    Velocity = 2,
    ProfileVelocity = 3,
    ProfileTorque = 4,
    Homing = 6,
    InterpolatedPosition = 7,
    CyclicSyncPosition = 8,
    CyclicSyncVelocity = 9,
    CyclicSyncTorque = 10,
}

impl Mode {
    pub const ALL: [Mode; 9] = [
        Mode::ProfilePosition,
        Mode::Velocity,
        Mode::ProfileVelocity,
        Mode::ProfileTorque,
        Mode::Homing,
        Mode::InterpolatedPosition,
        Mode::CyclicSyncPosition,
        Mode::CyclicSyncVelocity,
        Mode::CyclicSyncTorque,
    ];

    /// The 0x6060 value.
    pub fn number(self) -> i8 {
        self as i8
    }

    pub fn bit(self) -> u32 {
        self as u32 - 1
    }

    pub fn abbreviation(self) -> &'static str {
        match self {
            Mode::ProfilePosition => "PP",
            Mode::Velocity => "VL",
            Mode::ProfileVelocity => "PV",
            Mode::ProfileTorque => "PT",
            Mode::Homing => "HM",
            Mode::InterpolatedPosition => "IP",
            Mode::CyclicSyncPosition => "CSP",
            Mode::CyclicSyncVelocity => "CSV",
            Mode::CyclicSyncTorque => "CST",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SupportedModes(pub u32);

impl SupportedModes {
    pub fn contains(self, m: Mode) -> bool {
        self.0 & (1 << m.bit()) != 0
    }

    pub fn modes(self) -> Vec<Mode> {
        Mode::ALL
            .into_iter()
            .filter(|m| self.contains(*m))
            .collect()
    }

    /// Bits 16..31: manufacturer-specific modes.
    pub fn vendor_bits(self) -> u32 {
        self.0 >> 16
    }
}
