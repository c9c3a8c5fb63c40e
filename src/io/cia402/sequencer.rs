//! 1 kHz path. The master side of the CiA 402 power state machine, for any drive transport: the state from
//! each statusword, the controlword that walks the drive towards what is wanted (enable, disable, quick
//! stop, fault reset with its rising edge on bit 7), the enable-step timeout, and the torque gate. Sans-IO:
//! statuswords and the time in, controlwords out.

use super::{Cia402State, Command, cw, next_enable_command};

/// A statusword's meaning for the caller's fault latch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StatusEvent {
    /// The drive entered a fault state on its own (not while a reset is pending).
    Faulted { statusword: u16 },
    /// After a fault reset request, the drive has left its fault state.
    ResetDone,
}

/// The controlword to send now and what deciding it found, in this order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decision {
    pub controlword: u16,
    /// After a fault reset request, the drive has left its fault state.
    pub reset_done: bool,
    /// One step of the enable sequence did not happen within the timeout, in this state; the wish to
    /// enable is dropped and the drive told to shut down.
    pub enable_timeout: Option<Cia402State>,
}

/// The power sequencing of one drive.
#[derive(Clone, Copy, Debug)]
pub struct Sequencer {
    transition_timeout_ns: u64,
    statusword: u16,
    state: Option<Cia402State>,
    want_enabled: bool,
    quick_stop: bool,
    reset_pending: bool,
    last_controlword: u16,
    /// The state the enable sequence is waiting to leave, and since when.
    waiting_in: Option<(Option<Cia402State>, u64)>,
}

impl Sequencer {
    /// `transition_timeout_ns`: longest wait for one step of the enable sequence.
    pub fn new(transition_timeout_ns: u64, enable: bool) -> Self {
        Self {
            transition_timeout_ns,
            statusword: 0,
            state: None,
            want_enabled: enable,
            quick_stop: false,
            reset_pending: false,
            last_controlword: 0,
            waiting_in: None,
        }
    }

    pub fn state(&self) -> Option<Cia402State> {
        self.state
    }

    pub fn statusword(&self) -> u16 {
        self.statusword
    }

    pub fn reset_pending(&self) -> bool {
        self.reset_pending
    }

    /// Asked to be in operation enabled and there: the torque gate, before the caller's own conditions.
    pub fn operation_enabled(&self) -> bool {
        self.want_enabled && self.state == Some(Cia402State::OperationEnabled)
    }

    pub fn request_enable(&mut self) {
        self.want_enabled = true;
        self.quick_stop = false;
        self.waiting_in = None;
    }

    pub fn request_disable(&mut self) {
        self.want_enabled = false;
        self.quick_stop = false;
    }

    pub fn quick_stop(&mut self) {
        self.want_enabled = false;
        self.quick_stop = true;
    }

    /// Stop wanting torque (the caller latched a fault); the next controlword powers off.
    pub fn force_off(&mut self) {
        self.want_enabled = false;
    }

    /// Restart the enable-step timing (communication with the drive has just (re)started).
    pub fn restart_timing(&mut self) {
        self.waiting_in = None;
    }

    /// Ask for a fault reset (does not re-enable). `true` when the drive is in a fault state and the reset
    /// now waits for it to leave; `false` when there is nothing to reset on the drive side.
    pub fn request_fault_reset(&mut self) -> bool {
        self.want_enabled = false;
        if self.state.is_some_and(Cia402State::is_fault) {
            self.reset_pending = true;
            true
        } else {
            false
        }
    }

    /// A statusword from the drive. Undefined bit patterns keep the last known state.
    pub fn on_statusword(&mut self, statusword: u16) -> Option<StatusEvent> {
        let was_fault = self.state.is_some_and(Cia402State::is_fault);
        self.statusword = statusword;
        let state = Cia402State::from_statusword(statusword)?;
        if self.state != Some(state) {
            self.waiting_in = None;
        }
        self.state = Some(state);
        if state.is_fault() {
            (!was_fault && !self.reset_pending).then_some(StatusEvent::Faulted { statusword })
        } else if self.reset_pending {
            self.reset_pending = false;
            Some(StatusEvent::ResetDone)
        } else {
            None
        }
    }

    /// The controlword to send now.
    pub fn next_controlword(&mut self, now_ns: u64) -> Decision {
        let mut d = Decision {
            controlword: 0,
            reset_done: false,
            enable_timeout: None,
        };
        d.controlword = self.decide(now_ns, &mut d).controlword();
        self.last_controlword = d.controlword;
        d
    }

    fn decide(&mut self, now_ns: u64, d: &mut Decision) -> Command {
        let state = self.state;
        if self.reset_pending {
            if state.is_some_and(Cia402State::is_fault) {
                // A rising edge: bit 7 low for one cycle if it was high, then high.
                return if self.last_controlword & cw::FAULT_RESET != 0 {
                    Command::DisableVoltage
                } else {
                    Command::FaultReset
                };
            }
            self.reset_pending = false;
            d.reset_done = true;
        }
        if self.quick_stop {
            return Command::QuickStop;
        }
        if !self.want_enabled {
            // Power off, but never walk a disabled drive up the state machine.
            return match state {
                Some(
                    Cia402State::OperationEnabled
                    | Cia402State::SwitchedOn
                    | Cia402State::ReadyToSwitchOn,
                ) => Command::Shutdown,
                _ => Command::DisableVoltage,
            };
        }
        let Some(cmd) = next_enable_command(state.unwrap_or(Cia402State::SwitchOnDisabled)) else {
            return Command::EnableOperation;
        };
        match self.waiting_in {
            Some((s, since)) if s == state => {
                if now_ns.saturating_sub(since) > self.transition_timeout_ns {
                    self.want_enabled = false;
                    d.enable_timeout = Some(state.unwrap_or(Cia402State::NotReadyToSwitchOn));
                    return Command::Shutdown;
                }
            }
            _ => self.waiting_in = Some((state, now_ns)),
        }
        cmd
    }
}

/// The target torque to send in per mille of the rated torque: zero unless the gate is open and the rated
/// torque is known; non-finite torques send zero, out-of-range ones saturate.
pub fn gated_torque_per_mille(gate_open: bool, torque_nm: f64, rated_nm: Option<f64>) -> i16 {
    match (gate_open, rated_nm) {
        (true, Some(rated)) => super::torque_to_per_mille(torque_nm, rated),
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::cia402::transition;

    /// A drive that follows the controlwords it is sent (bit-7 edges included).
    fn drive_follows(seq: &mut Sequencer, state: &mut Cia402State, now_ns: u64) -> Decision {
        let d = seq.next_controlword(now_ns);
        let edge = d.controlword & cw::FAULT_RESET != 0;
        *state = transition(*state, Command::from_controlword(d.controlword), edge);
        seq.on_statusword(state.statusword_bits());
        d
    }

    #[test]
    fn walks_to_operation_enabled_then_resets_a_fault_on_a_rising_edge() {
        let mut seq = Sequencer::new(1000, false);
        let mut state = Cia402State::SwitchOnDisabled;
        assert_eq!(seq.on_statusword(state.statusword_bits()), None);
        seq.request_enable();
        for t in 0..3 {
            drive_follows(&mut seq, &mut state, t);
        }
        assert_eq!(state, Cia402State::OperationEnabled);
        assert!(seq.operation_enabled());
        assert_eq!(gated_torque_per_mille(true, 0.025, Some(0.1)), 250);
        assert_eq!(gated_torque_per_mille(false, 0.025, Some(0.1)), 0);
        assert_eq!(gated_torque_per_mille(true, 0.025, None), 0);

        assert_eq!(
            seq.on_statusword(Cia402State::Fault.statusword_bits()),
            Some(StatusEvent::Faulted { statusword: 0x08 })
        );
        state = Cia402State::Fault;
        assert!(seq.request_fault_reset());
        assert!(!seq.operation_enabled());
        let d = drive_follows(&mut seq, &mut state, 10);
        assert_eq!(d.controlword, Command::FaultReset.controlword());
        assert_eq!(state, Cia402State::SwitchOnDisabled);
        assert!(!seq.reset_pending());
        // Not asked to enable again: the drive stays off.
        let d = drive_follows(&mut seq, &mut state, 11);
        assert_eq!(d.controlword, Command::DisableVoltage.controlword());
    }

    #[test]
    fn a_stuck_enable_step_times_out_and_shuts_down() {
        let mut seq = Sequencer::new(1000, true);
        seq.on_statusword(Cia402State::SwitchOnDisabled.statusword_bits());
        assert_eq!(
            seq.next_controlword(0).controlword,
            Command::Shutdown.controlword()
        );
        assert_eq!(seq.next_controlword(1000).enable_timeout, None);
        let d = seq.next_controlword(1001);
        assert_eq!(d.enable_timeout, Some(Cia402State::SwitchOnDisabled));
        assert_eq!(d.controlword, Command::Shutdown.controlword());
        assert!(!seq.operation_enabled());
    }
}
