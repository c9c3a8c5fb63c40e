//! 1 kHz path. The CiA 402 drive profile, shared by every drive transport (CANopen today, EtherCAT CoE
//! next) and by the simulated drive: the objects used, statusword / controlword bits, the power state
//! decoded from the statusword, the device-control commands encoded into (and decoded from) the
//! controlword, the drive-side transition function, the master-side sequencing (`sequencer`) and the torque
//! scaling in per mille of the rated torque.

pub mod sequencer;

/// Torque in Nm → per mille of `rated_nm`, rounded and saturated to i16 (NaN → 0).
pub fn torque_to_per_mille(torque_nm: f64, rated_nm: f64) -> i16 {
    let pm = (torque_nm / rated_nm * 1000.0).round();
    if pm.is_nan() {
        0
    } else {
        // `as` saturates for out-of-range floats.
        pm.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
    }
}

/// Per mille of `rated_nm` → Nm.
pub fn per_mille_to_torque(per_mille: i16, rated_nm: f64) -> f64 {
    f64::from(per_mille) * rated_nm / 1000.0
}

/// Statusword 0x6041 bits.
pub mod sw {
    pub const READY_TO_SWITCH_ON: u16 = 1 << 0;
    pub const SWITCHED_ON: u16 = 1 << 1;
    pub const OPERATION_ENABLED: u16 = 1 << 2;
    pub const FAULT: u16 = 1 << 3;
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Active low: 0 means a quick stop is in progress.
    pub const QUICK_STOP: u16 = 1 << 5;
    pub const SWITCH_ON_DISABLED: u16 = 1 << 6;
    pub const WARNING: u16 = 1 << 7;
    pub const REMOTE: u16 = 1 << 9;
    pub const TARGET_REACHED: u16 = 1 << 10;
    pub const INTERNAL_LIMIT_ACTIVE: u16 = 1 << 11;
}

/// Controlword 0x6040 bits.
pub mod cw {
    pub const SWITCH_ON: u16 = 1 << 0;
    pub const ENABLE_VOLTAGE: u16 = 1 << 1;
    /// Active low: 0 requests a quick stop.
    pub const QUICK_STOP: u16 = 1 << 2;
    pub const ENABLE_OPERATION: u16 = 1 << 3;
    /// Acts on its rising edge.
    pub const FAULT_RESET: u16 = 1 << 7;
    pub const HALT: u16 = 1 << 8;
}

/// Mode of operation 0x6060 / display 0x6061: cyclic synchronous torque.
pub const MODE_CST: i8 = 10;

/// The power state machine of a CiA 402 drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Cia402State {
    NotReadyToSwitchOn,
    SwitchOnDisabled,
    ReadyToSwitchOn,
    SwitchedOn,
    OperationEnabled,
    QuickStopActive,
    FaultReactionActive,
    Fault,
}

/// (mask, value, state) per CiA 402 Table 30.
const STATE_PATTERNS: [(u16, u16, Cia402State); 8] = [
    (0x4F, 0x00, Cia402State::NotReadyToSwitchOn),
    (0x4F, 0x40, Cia402State::SwitchOnDisabled),
    (0x6F, 0x21, Cia402State::ReadyToSwitchOn),
    (0x6F, 0x23, Cia402State::SwitchedOn),
    (0x6F, 0x27, Cia402State::OperationEnabled),
    (0x6F, 0x07, Cia402State::QuickStopActive),
    (0x4F, 0x0F, Cia402State::FaultReactionActive),
    (0x4F, 0x08, Cia402State::Fault),
];

impl Cia402State {
    /// The state a statusword shows; `None` for bit patterns the profile does not define.
    pub fn from_statusword(statusword: u16) -> Option<Self> {
        STATE_PATTERNS
            .iter()
            .find(|(mask, value, _)| statusword & mask == *value)
            .map(|(_, _, s)| *s)
    }

    /// The state bits (0-3, 5, 6) a drive in this state reports; other bits are the drive's to add.
    pub fn statusword_bits(self) -> u16 {
        match self {
            Self::NotReadyToSwitchOn => 0x00,
            Self::SwitchOnDisabled => 0x40,
            Self::ReadyToSwitchOn => 0x21,
            Self::SwitchedOn => 0x23,
            Self::OperationEnabled => 0x27,
            Self::QuickStopActive => 0x07,
            Self::FaultReactionActive => 0x0F,
            Self::Fault => 0x08,
        }
    }

    pub fn is_fault(self) -> bool {
        matches!(self, Self::Fault | Self::FaultReactionActive)
    }
}

/// Device-control commands (CiA 402 Table 28).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    Shutdown,
    /// Also "disable operation" (the same bits) when sent in operation enabled.
    SwitchOn,
    EnableOperation,
    DisableVoltage,
    QuickStop,
    /// The controlword with bit 7 set; the drive acts on its rising edge.
    FaultReset,
}

impl Command {
    pub fn controlword(self) -> u16 {
        match self {
            Self::Shutdown => cw::QUICK_STOP | cw::ENABLE_VOLTAGE,
            Self::SwitchOn => cw::QUICK_STOP | cw::ENABLE_VOLTAGE | cw::SWITCH_ON,
            Self::EnableOperation => {
                cw::ENABLE_OPERATION | cw::QUICK_STOP | cw::ENABLE_VOLTAGE | cw::SWITCH_ON
            }
            Self::DisableVoltage => 0,
            Self::QuickStop => cw::ENABLE_VOLTAGE,
            Self::FaultReset => cw::FAULT_RESET,
        }
    }

    /// Decodes a controlword as a drive does (bit 7 wins; then disable voltage, quick stop, shutdown).
    pub fn from_controlword(controlword: u16) -> Self {
        if controlword & cw::FAULT_RESET != 0 {
            Self::FaultReset
        } else if controlword & cw::ENABLE_VOLTAGE == 0 {
            Self::DisableVoltage
        } else if controlword & cw::QUICK_STOP == 0 {
            Self::QuickStop
        } else if controlword & cw::SWITCH_ON == 0 {
            Self::Shutdown
        } else if controlword & cw::ENABLE_OPERATION == 0 {
            Self::SwitchOn
        } else {
            Self::EnableOperation
        }
    }
}

/// The drive's next state for a command (CiA 402 Figure 7 transitions 2-12, 15, 16; 3 + 4 for "switch on +
/// enable operation" from ready to switch on). `fault_reset_edge` is
/// true only on the controlword whose bit 7 rose. Faults (13, 14) and the automatic transition 1 are the
/// drive's own business and not modelled here.
pub fn transition(state: Cia402State, command: Command, fault_reset_edge: bool) -> Cia402State {
    use Cia402State as S;
    use Command as C;
    match (state, command) {
        (S::Fault, C::FaultReset) if fault_reset_edge => S::SwitchOnDisabled,
        (S::Fault | S::FaultReactionActive | S::NotReadyToSwitchOn, _) => state,
        (_, C::FaultReset) => state,
        (S::SwitchOnDisabled, C::Shutdown) => S::ReadyToSwitchOn,
        (S::SwitchOnDisabled, _) => state,
        (S::ReadyToSwitchOn, C::SwitchOn) => S::SwitchedOn,
        // "Switch on + enable operation": transition 3, then 4 at once.
        (S::ReadyToSwitchOn, C::EnableOperation) => S::OperationEnabled,
        (S::ReadyToSwitchOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
        (S::ReadyToSwitchOn, _) => state,
        (S::SwitchedOn, C::EnableOperation) => S::OperationEnabled,
        (S::SwitchedOn, C::Shutdown) => S::ReadyToSwitchOn,
        (S::SwitchedOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
        (S::SwitchedOn, _) => state,
        (S::OperationEnabled, C::SwitchOn) => S::SwitchedOn,
        (S::OperationEnabled, C::Shutdown) => S::ReadyToSwitchOn,
        (S::OperationEnabled, C::DisableVoltage) => S::SwitchOnDisabled,
        (S::OperationEnabled, C::QuickStop) => S::QuickStopActive,
        (S::OperationEnabled, C::EnableOperation) => state,
        (S::QuickStopActive, C::DisableVoltage) => S::SwitchOnDisabled,
        (S::QuickStopActive, C::EnableOperation) => S::OperationEnabled,
        (S::QuickStopActive, _) => state,
    }
}

/// The command a master sends from `state` to move one step towards operation enabled; `None` in fault
/// states (those need a fault reset) and when already there.
pub fn next_enable_command(state: Cia402State) -> Option<Command> {
    use Cia402State as S;
    match state {
        S::SwitchOnDisabled | S::NotReadyToSwitchOn => Some(Command::Shutdown),
        S::ReadyToSwitchOn => Some(Command::SwitchOn),
        S::SwitchedOn => Some(Command::EnableOperation),
        S::QuickStopActive => Some(Command::DisableVoltage),
        S::OperationEnabled | S::Fault | S::FaultReactionActive => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [Cia402State; 8] = [
        Cia402State::NotReadyToSwitchOn,
        Cia402State::SwitchOnDisabled,
        Cia402State::ReadyToSwitchOn,
        Cia402State::SwitchedOn,
        Cia402State::OperationEnabled,
        Cia402State::QuickStopActive,
        Cia402State::FaultReactionActive,
        Cia402State::Fault,
    ];

    #[test]
    fn per_mille_conversion() {
        // rated 0.1 Nm: 0.025 Nm is 250 ‰.
        assert_eq!(torque_to_per_mille(0.025, 0.1), 250);
        assert_eq!(torque_to_per_mille(-1e9, 0.1), i16::MIN);
        assert_eq!(torque_to_per_mille(f64::NAN, 0.1), 0);
        assert!((per_mille_to_torque(250, 0.1) - 0.025).abs() < 1e-12);
    }

    #[test]
    fn statusword_patterns_decode_as_documented() {
        // Typical words from a real drive, with voltage/remote/target-reached bits set.
        assert_eq!(
            Cia402State::from_statusword(0x0250),
            Some(Cia402State::SwitchOnDisabled)
        );
        assert_eq!(
            Cia402State::from_statusword(0x0231),
            Some(Cia402State::ReadyToSwitchOn)
        );
        assert_eq!(
            Cia402State::from_statusword(0x0637),
            Some(Cia402State::OperationEnabled)
        );
        assert_eq!(
            Cia402State::from_statusword(0x0617),
            Some(Cia402State::QuickStopActive)
        );
        assert_eq!(
            Cia402State::from_statusword(0x0218),
            Some(Cia402State::Fault)
        );
        // Bits 0-3 = 0001 with bit 5 clear and bit 6 clear is undefined.
        assert_eq!(Cia402State::from_statusword(0x0001), None);
        for s in ALL {
            assert_eq!(Cia402State::from_statusword(s.statusword_bits()), Some(s));
            assert_eq!(
                Cia402State::from_statusword(
                    s.statusword_bits() | sw::VOLTAGE_ENABLED | sw::REMOTE
                ),
                Some(s)
            );
        }
    }

    #[test]
    fn controlwords_round_trip_and_walk_to_enabled() {
        for c in [
            Command::Shutdown,
            Command::SwitchOn,
            Command::EnableOperation,
            Command::DisableVoltage,
            Command::QuickStop,
            Command::FaultReset,
        ] {
            assert_eq!(Command::from_controlword(c.controlword()), c);
        }
        assert_eq!(Command::Shutdown.controlword(), 0x06);
        assert_eq!(Command::SwitchOn.controlword(), 0x07);
        assert_eq!(Command::EnableOperation.controlword(), 0x0F);
        assert_eq!(Command::QuickStop.controlword(), 0x02);
        let mut s = Cia402State::SwitchOnDisabled;
        let mut steps = 0;
        while let Some(c) = next_enable_command(s) {
            s = transition(s, c, false);
            steps += 1;
            assert!(steps < 5);
        }
        assert_eq!((s, steps), (Cia402State::OperationEnabled, 3));
        assert_eq!(
            transition(s, Command::QuickStop, false),
            Cia402State::QuickStopActive
        );
        // 0x0F from "ready to switch on" switches on and enables in one go; from "switch on disabled" it
        // does nothing (that needs a shutdown first).
        assert_eq!(
            transition(
                Cia402State::ReadyToSwitchOn,
                Command::EnableOperation,
                false
            ),
            Cia402State::OperationEnabled
        );
        assert_eq!(
            transition(
                Cia402State::SwitchOnDisabled,
                Command::EnableOperation,
                false
            ),
            Cia402State::SwitchOnDisabled
        );
        assert_eq!(
            transition(Cia402State::Fault, Command::FaultReset, false),
            Cia402State::Fault
        );
        assert_eq!(
            transition(Cia402State::Fault, Command::FaultReset, true),
            Cia402State::SwitchOnDisabled
        );
    }
}
