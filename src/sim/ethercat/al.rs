//! The application-layer state machine of an EtherCAT SubDevice (ETG.1000.6 §6.4): which AL control
//! requests are valid from which state, and the AL status codes a SubDevice answers a refused one with.
//! Pure functions and types; the ESC applies the result to its AL status registers.

use core::fmt;

/// An EtherCAT AL state as it appears in AL control/status bits 0-3.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum AlState {
    Init = 1,
    PreOp = 2,
    Boot = 3,
    SafeOp = 4,
    Op = 8,
}

impl AlState {
    /// The state a 4-bit request field names, `None` for the unknown values.
    pub fn from_bits(bits: u8) -> Option<Self> {
        match bits & 0x0F {
            1 => Some(Self::Init),
            2 => Some(Self::PreOp),
            3 => Some(Self::Boot),
            4 => Some(Self::SafeOp),
            8 => Some(Self::Op),
            _ => None,
        }
    }

    pub fn bits(self) -> u8 {
        self as u8
    }

    /// Rank for "higher/lower" comparisons (BOOT sits beside PRE-OP, above INIT).
    fn rank(self) -> u8 {
        match self {
            Self::Init => 0,
            Self::PreOp | Self::Boot => 1,
            Self::SafeOp => 2,
            Self::Op => 3,
        }
    }

    /// True when `self` is a higher state than `other`.
    pub fn is_above(self, other: Self) -> bool {
        self.rank() > other.rank()
    }
}

impl fmt::Display for AlState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Init => "INIT",
            Self::PreOp => "PRE-OP",
            Self::Boot => "BOOT",
            Self::SafeOp => "SAFE-OP",
            Self::Op => "OP",
        })
    }
}

/// An AL status code (register 0x0134, ETG.1000.6 Table 11).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct AlStatusCode(pub u16);

impl AlStatusCode {
    pub const NO_ERROR: Self = Self(0x0000);
    pub const UNSPECIFIED: Self = Self(0x0001);
    pub const INVALID_STATE_CHANGE: Self = Self(0x0011);
    pub const UNKNOWN_STATE: Self = Self(0x0012);
    pub const BOOTSTRAP_NOT_SUPPORTED: Self = Self(0x0013);
    pub const INVALID_MAILBOX_CONFIG: Self = Self(0x0016);
    pub const INVALID_SM_CONFIG: Self = Self(0x0017);
    pub const SYNC_ERROR: Self = Self(0x001A);
    pub const SM_WATCHDOG: Self = Self(0x001B);
    pub const INVALID_OUTPUT_CONFIG: Self = Self(0x001D);
    pub const INVALID_INPUT_CONFIG: Self = Self(0x001E);
    pub const INVALID_DC_SYNC_CONFIG: Self = Self(0x0030);
    pub const NO_VALID_OUTPUTS: Self = Self(0x0034);
}

impl fmt::Display for AlStatusCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match *self {
            Self::NO_ERROR => "no error",
            Self::UNSPECIFIED => "unspecified error",
            Self::INVALID_STATE_CHANGE => "invalid requested state change",
            Self::UNKNOWN_STATE => "unknown requested state",
            Self::BOOTSTRAP_NOT_SUPPORTED => "bootstrap not supported",
            Self::INVALID_MAILBOX_CONFIG => "invalid mailbox configuration",
            Self::INVALID_SM_CONFIG => "invalid sync manager configuration",
            Self::SYNC_ERROR => "synchronization error",
            Self::SM_WATCHDOG => "sync manager watchdog",
            Self::INVALID_OUTPUT_CONFIG => "invalid output configuration",
            Self::INVALID_INPUT_CONFIG => "invalid input configuration",
            Self::INVALID_DC_SYNC_CONFIG => "invalid DC sync configuration",
            Self::NO_VALID_OUTPUTS => "no valid outputs",
            _ => "AL status code",
        };
        write!(f, "{what} ({:#06x})", self.0)
    }
}

/// Whether `from → to` is a transition of the state machine (ETG.1000.6 Figure 9). Staying is allowed.
/// `Err` carries the code a SubDevice sets when the request names a state it cannot go to from here.
pub fn check_transition(from: AlState, to: AlState) -> Result<(), AlStatusCode> {
    use AlState::*;
    if to == Boot && from != Boot {
        // INIT → BOOT would be valid, but this SubDevice has no bootstrap mailbox.
        return if from == Init {
            Err(AlStatusCode::BOOTSTRAP_NOT_SUPPORTED)
        } else {
            Err(AlStatusCode::INVALID_STATE_CHANGE)
        };
    }
    let ok = match (from, to) {
        (a, b) if a == b => true,
        (_, Init) => true,
        (Init, PreOp) => true,
        (Boot, _) => false,
        (PreOp, SafeOp) | (SafeOp, PreOp) | (SafeOp, Op) | (Op, SafeOp) | (Op, PreOp) => true,
        _ => false,
    };
    if ok {
        Ok(())
    } else {
        Err(AlStatusCode::INVALID_STATE_CHANGE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use AlState::*;

    #[test]
    fn transitions() {
        assert_eq!(check_transition(Init, PreOp), Ok(()));
        assert_eq!(check_transition(PreOp, SafeOp), Ok(()));
        assert_eq!(check_transition(SafeOp, Op), Ok(()));
        assert_eq!(check_transition(Op, Init), Ok(()));
        assert_eq!(check_transition(Op, PreOp), Ok(()));
        assert_eq!(
            check_transition(Init, Op),
            Err(AlStatusCode::INVALID_STATE_CHANGE)
        );
        assert_eq!(
            check_transition(Init, SafeOp),
            Err(AlStatusCode::INVALID_STATE_CHANGE)
        );
        assert_eq!(
            check_transition(PreOp, Op),
            Err(AlStatusCode::INVALID_STATE_CHANGE)
        );
        assert_eq!(
            check_transition(Init, Boot),
            Err(AlStatusCode::BOOTSTRAP_NOT_SUPPORTED)
        );
        assert_eq!(AlState::from_bits(5), None);
        assert!(Op.is_above(SafeOp) && !Boot.is_above(PreOp));
    }
}
