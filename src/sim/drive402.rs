//! The drive side of the CiA 402 power state machine: controlword in, state and statusword out.
//!
//! The master's view of the same machine (reading the statusword, sequencing the controlword) lives in
//! `bus/`; this is the device that answers it. Pure: no clock, no frames.

/// The CiA 402 power states.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PowerState {
    NotReadyToSwitchOn,
    SwitchOnDisabled,
    ReadyToSwitchOn,
    SwitchedOn,
    OperationEnabled,
    QuickStopActive,
    FaultReactionActive,
    Fault,
}

/// The commands a controlword encodes (CiA 402 table "device control commands").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Command {
    Shutdown,
    SwitchOn,
    SwitchOnEnable,
    DisableVoltage,
    QuickStop,
}

fn command(cw: u16) -> Command {
    let bit = |n: u16| cw & (1 << n) != 0;
    let (so, ev, qs, eo) = (bit(0), bit(1), bit(2), bit(3));
    if !ev {
        return Command::DisableVoltage;
    }
    if !qs {
        return Command::QuickStop;
    }
    // "Disable operation" is the "switch on" pattern sent in operation enabled.
    match (so, eo) {
        (false, _) => Command::Shutdown,
        (true, false) => Command::SwitchOn,
        (true, true) => Command::SwitchOnEnable,
    }
}

/// Controlword bit 7: a rising edge resets a fault.
const FAULT_RESET: u16 = 1 << 7;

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
    pub fn controlword(&mut self, cw: u16) -> bool {
        use PowerState::*;
        let reset_edge = cw & FAULT_RESET != 0 && self.last_cw & FAULT_RESET == 0;
        self.last_cw = cw;
        if self.state == Fault {
            if reset_edge && !self.fault_present {
                self.state = SwitchOnDisabled; // transition 15
                return true;
            }
            return false;
        }
        if cw & FAULT_RESET != 0 {
            // While bit 7 is high outside `Fault` no other command is acted on.
            return false;
        }
        let cmd = command(cw);
        self.state = match (self.state, cmd) {
            (NotReadyToSwitchOn | FaultReactionActive | Fault, _) => self.state,
            (SwitchOnDisabled, Command::Shutdown) => ReadyToSwitchOn, // 2
            (SwitchOnDisabled, _) => SwitchOnDisabled,
            (ReadyToSwitchOn, Command::SwitchOn) => SwitchedOn, // 3
            (ReadyToSwitchOn, Command::SwitchOnEnable) => OperationEnabled, // 3 + 4
            (ReadyToSwitchOn, Command::DisableVoltage | Command::QuickStop) => SwitchOnDisabled, // 7
            (ReadyToSwitchOn, _) => ReadyToSwitchOn,
            (SwitchedOn, Command::SwitchOnEnable) => OperationEnabled, // 4
            (SwitchedOn, Command::Shutdown) => ReadyToSwitchOn,        // 6
            (SwitchedOn, Command::DisableVoltage | Command::QuickStop) => SwitchOnDisabled, // 10
            (SwitchedOn, _) => SwitchedOn,
            (OperationEnabled, Command::SwitchOn) => SwitchedOn, // 5
            (OperationEnabled, Command::Shutdown) => ReadyToSwitchOn, // 8
            (OperationEnabled, Command::DisableVoltage) => SwitchOnDisabled, // 9
            (OperationEnabled, Command::QuickStop) => QuickStopActive, // 11
            (OperationEnabled, Command::SwitchOnEnable) => OperationEnabled,
            (QuickStopActive, Command::DisableVoltage) => SwitchOnDisabled, // 12
            (QuickStopActive, Command::SwitchOnEnable) => OperationEnabled, // 16
            (QuickStopActive, _) => QuickStopActive,
        };
        false
    }

    /// Torque may only be produced in `OperationEnabled`.
    pub fn torque_enabled(&self) -> bool {
        self.state == PowerState::OperationEnabled
    }

    /// The statusword for the current state. `remote`: bit 9 (the drive follows the bus);
    /// `following`: bit 12 in CST (the drive follows the target torque).
    pub fn statusword(&self, warning: bool, internal_limit: bool) -> u16 {
        use PowerState::*;
        // bits: 0 ready to switch on, 1 switched on, 2 operation enabled, 3 fault, 4 voltage enabled,
        // 5 quick stop (active low), 6 switch on disabled.
        let base: u16 = match self.state {
            NotReadyToSwitchOn => 0x0000,
            SwitchOnDisabled => 0x0040,
            ReadyToSwitchOn => 0x0031,
            SwitchedOn => 0x0033,
            OperationEnabled => 0x0037,
            QuickStopActive => 0x0017,
            FaultReactionActive => 0x001F,
            Fault => 0x0018,
        };
        let mut sw = base | (1 << 9);
        if warning {
            sw |= 1 << 7;
        }
        if internal_limit {
            sw |= 1 << 11;
        }
        if self.state == OperationEnabled {
            sw |= 1 << 12;
        }
        sw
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
        assert_eq!(d.statusword(false, false) & 0x6F, 0x00);
        d.initialised();
        assert_eq!(d.statusword(false, false) & 0x6F, 0x40);
        d.controlword(0x06);
        assert_eq!(d.state(), PowerState::ReadyToSwitchOn);
        assert_eq!(d.statusword(false, false) & 0x6F, 0x21);
        d.controlword(0x07);
        assert_eq!(d.state(), PowerState::SwitchedOn);
        assert_eq!(d.statusword(false, false) & 0x6F, 0x23);
        d.controlword(0x0F);
        assert_eq!(d.state(), PowerState::OperationEnabled);
        assert_eq!(d.statusword(false, false) & 0x6F, 0x27);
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
        assert_eq!(d.statusword(false, false) & 0x6F, 0x07);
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
        assert_eq!(d.statusword(false, false) & 0x4F, 0x08);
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
