//! The drive side of the CiA 402 power state machine: controlword in, state and statusword out.
//!
//! The transition table is the shared one in `bus::canopen::cia402`; this adds what only a device has:
//! the automatic transitions (power-up, fault reaction), a fault condition that blocks fault reset while it
//! lasts, the rising-edge detection of controlword bit 7, and the statusword's extra bits. Pure: no clock,
//! no frames.

pub use crate::io::cia402::Cia402State as PowerState;
use crate::io::cia402::{Command, cw, sw, transition};

/// Statusword bit 12 in cyclic synchronous modes: the drive follows the target value.
const CST_FOLLOWING: u16 = 1 << 12;

/// The drive's power state machine.
#[derive(Clone, Copy, Debug)]
pub struct Drive402 {
    state: PowerState,
    last_cw: u16,
    /// A fault condition that is still present: fault reset cannot leave `Fault` while it is.
    fault_present: bool,
}

impl Default for Drive402 {
    fn default() -> Self {
        Self::new()
    }
}

impl Drive402 {
    pub fn new() -> Self {
        Self {
            state: PowerState::NotReadyToSwitchOn,
            last_cw: 0,
            fault_present: false,
        }
    }

    pub fn state(&self) -> PowerState {
        self.state
    }

    /// Self-test done (transition 1): the drive becomes controllable.
    pub fn initialised(&mut self) {
        if self.state == PowerState::NotReadyToSwitchOn {
            self.state = PowerState::SwitchOnDisabled;
        }
    }

    /// A fault occurred (transition 13); it stays present until `clear_fault`.
    pub fn raise_fault(&mut self) {
        self.fault_present = true;
        if self.state != PowerState::Fault {
            self.state = PowerState::FaultReactionActive;
        }
    }

    /// The fault condition went away; a fault reset may now leave `Fault`.
    pub fn clear_fault(&mut self) {
        self.fault_present = false;
    }

    /// Time passes: the fault reaction completes (transition 14). In torque mode the reaction is
    /// "torque off", which takes one cycle.
    pub fn tick(&mut self) {
        if self.state == PowerState::FaultReactionActive {
            self.state = PowerState::Fault;
        }
    }

    /// A new controlword (from an RPDO or an SDO write). Returns `true` when a fault reset edge was seen in
    /// `Fault`, so the owner can clear its error code.
    pub fn controlword(&mut self, word: u16) -> bool {
        let reset_edge = word & cw::FAULT_RESET != 0 && self.last_cw & cw::FAULT_RESET == 0;
        self.last_cw = word;
        if self.state == PowerState::Fault && self.fault_present {
            return false;
        }
        let before = self.state;
        self.state = transition(self.state, Command::from_controlword(word), reset_edge);
        before == PowerState::Fault && self.state != PowerState::Fault
    }

    /// Torque may only be produced in `OperationEnabled`.
    pub fn torque_enabled(&self) -> bool {
        self.state == PowerState::OperationEnabled
    }

    /// The statusword for the current state; `internal_limit` when the torque command was clamped.
    pub fn statusword(&self, internal_limit: bool) -> u16 {
        use PowerState::*;
        let mut word = self.state.statusword_bits() | sw::REMOTE;
        // Voltage is applied from "ready to switch on" on, and during a fault reaction.
        if matches!(
            self.state,
            ReadyToSwitchOn | SwitchedOn | OperationEnabled | QuickStopActive | FaultReactionActive
        ) {
            word |= sw::VOLTAGE_ENABLED;
        }
        if internal_limit {
            word |= sw::INTERNAL_LIMIT_ACTIVE;
        }
        if self.state == OperationEnabled {
            word |= CST_FOLLOWING;
        }
        word
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enabled() -> Drive402 {
        let mut d = Drive402::new();
        d.initialised();
        d.controlword(0x06);
        d.controlword(0x07);
        d.controlword(0x0F);
        d
    }

    #[test]
    fn enable_sequence_passes_every_state() {
        let mut d = Drive402::new();
        assert_eq!(d.statusword(false) & 0x6F, 0x00);
        d.initialised();
        assert_eq!(d.statusword(false) & 0x6F, 0x40);
        d.controlword(0x06);
        assert_eq!(d.state(), PowerState::ReadyToSwitchOn);
        assert_eq!(d.statusword(false) & 0x6F, 0x21);
        d.controlword(0x07);
        assert_eq!(d.state(), PowerState::SwitchedOn);
        assert_eq!(d.statusword(false) & 0x6F, 0x23);
        d.controlword(0x0F);
        assert_eq!(d.state(), PowerState::OperationEnabled);
        assert_eq!(d.statusword(false) & 0x6F, 0x27);
        assert!(d.torque_enabled());
    }

    #[test]
    fn switch_on_disabled_ignores_enable_without_shutdown() {
        let mut d = Drive402::new();
        d.initialised();
        d.controlword(0x0F);
        assert_eq!(d.state(), PowerState::SwitchOnDisabled);
        assert!(!d.torque_enabled());
    }

    #[test]
    fn quick_stop_and_disable_paths() {
        let mut d = enabled();
        d.controlword(0x02);
        assert_eq!(d.state(), PowerState::QuickStopActive);
        assert!(!d.torque_enabled());
        assert_eq!(d.statusword(false) & 0x6F, 0x07);
        d.controlword(0x00);
        assert_eq!(d.state(), PowerState::SwitchOnDisabled);
        let mut d = enabled();
        d.controlword(0x07);
        assert_eq!(d.state(), PowerState::SwitchedOn);
        d.controlword(0x06);
        assert_eq!(d.state(), PowerState::ReadyToSwitchOn);
    }

    #[test]
    fn fault_needs_reaction_then_rising_edge_reset_once_cleared() {
        let mut d = enabled();
        d.raise_fault();
        assert_eq!(d.state(), PowerState::FaultReactionActive);
        assert!(!d.torque_enabled());
        d.tick();
        assert_eq!(d.state(), PowerState::Fault);
        assert_eq!(d.statusword(false) & 0x4F, 0x08);
        // Fault still present: reset edge has no effect.
        assert!(!d.controlword(0x80));
        assert_eq!(d.state(), PowerState::Fault);
        d.clear_fault();
        // Bit 7 still high: no edge.
        assert!(!d.controlword(0x80));
        assert_eq!(d.state(), PowerState::Fault);
        d.controlword(0x00);
        assert!(d.controlword(0x80));
        assert_eq!(d.state(), PowerState::SwitchOnDisabled);
        // Enable commands are ignored while bit 7 stays high.
        d.controlword(0x86);
        assert_eq!(d.state(), PowerState::SwitchOnDisabled);
    }
}
