//! The drive side of the CiA 402 power state machine: controlword in, state and statusword out.
//!
//! The transition table is the shared one in `bus::canopen::cia402`; this adds what only a device has:
//! the automatic transitions (power-up, fault reaction), a fault condition that blocks fault reset while it
//! lasts, the rising-edge detection of controlword bit 7, the statusword's extra bits, the drive's own
//! commands (a reaction to a lost master, its quick-stop input), and inputs that forbid operation (STO, a
//! held quick-stop input). Ramps are the node's: it says when a quick stop or a fault reaction has reached
//! zero torque. Pure: no clock, no frames.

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
    /// Safe torque off: the power stage cannot be energised (statusword bit 4 clear, no operation).
    sto: bool,
    /// Something outside the master forbids operation enabled (STO, an active quick-stop input).
    inhibit: bool,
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
            sto: false,
            inhibit: false,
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

    /// Whether a fault condition is present (fault reset cannot leave `Fault`).
    pub fn set_fault_present(&mut self, present: bool) {
        self.fault_present = present;
    }

    /// The fault reaction has completed (transition 14).
    pub fn fault_reaction_done(&mut self) {
        if self.state == PowerState::FaultReactionActive {
            self.state = PowerState::Fault;
        }
    }

    /// The quick stop has completed with an option that ends in switch on disabled (transition 12).
    pub fn quick_stop_done(&mut self) {
        if self.state == PowerState::QuickStopActive {
            self.state = PowerState::SwitchOnDisabled;
        }
    }

    /// A command the drive gives itself (a reaction to a lost master, its quick-stop input): the same
    /// transitions as from the controlword, without the controlword's edge history.
    pub fn command(&mut self, c: Command) {
        self.state = transition(self.state, c, false);
    }

    /// Safe torque off on or off. On: the power stage is off at once, so every state with torque or with
    /// voltage applied for it (operation enabled, quick stop active) drops to switch on disabled; "ready to
    /// switch on" and "switched on" are still reachable but show no voltage, and operation stays refused
    /// while it lasts.
    pub fn set_sto(&mut self, active: bool) {
        self.sto = active;
        if active
            && matches!(
                self.state,
                PowerState::OperationEnabled | PowerState::QuickStopActive
            )
        {
            self.state = PowerState::SwitchOnDisabled;
        }
    }

    pub fn sto(&self) -> bool {
        self.sto
    }

    /// An input outside the master (a held quick-stop input) forbids entering operation enabled.
    pub fn set_inhibit(&mut self, inhibit: bool) {
        self.inhibit = inhibit;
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
        let next = transition(self.state, Command::from_controlword(word), reset_edge);
        if next == PowerState::OperationEnabled && (self.sto || self.inhibit) {
            // Refused: the drive stays where it is ("switched on" or "quick stop active").
            return false;
        }
        self.state = next;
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
        // Voltage is applied from "ready to switch on" on, and during a fault reaction; never under STO.
        if !self.sto
            && matches!(
                self.state,
                ReadyToSwitchOn
                    | SwitchedOn
                    | OperationEnabled
                    | QuickStopActive
                    | FaultReactionActive
            )
        {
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
        d.fault_reaction_done();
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

    #[test]
    fn sto_drops_operation_clears_voltage_and_refuses_enable() {
        let mut d = enabled();
        d.set_sto(true);
        assert_eq!(d.state(), PowerState::SwitchOnDisabled);
        d.controlword(0x06);
        d.controlword(0x07);
        assert_eq!(d.state(), PowerState::SwitchedOn);
        assert_eq!(d.statusword(false) & 0x7F, 0x23, "switched on, no voltage");
        d.controlword(0x0F);
        assert_eq!(d.state(), PowerState::SwitchedOn);
        d.set_sto(false);
        assert_ne!(d.statusword(false) & 0x10, 0);
        d.controlword(0x0F);
        assert_eq!(d.state(), PowerState::OperationEnabled);
    }

    #[test]
    fn own_commands_follow_the_transition_table() {
        let mut d = enabled();
        d.command(Command::QuickStop);
        assert_eq!(d.state(), PowerState::QuickStopActive);
        d.set_inhibit(true);
        d.controlword(0x0F);
        assert_eq!(d.state(), PowerState::QuickStopActive);
        d.quick_stop_done();
        assert_eq!(d.state(), PowerState::SwitchOnDisabled);
        let mut d = enabled();
        d.command(Command::DisableVoltage);
        assert_eq!(d.state(), PowerState::SwitchOnDisabled);
    }
}
