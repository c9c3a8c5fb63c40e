//! The node's network management: boot-up, NMT commands, its heartbeat producer and the master's
//! heartbeat it consumes.

// A part of the node: it shares the node's state and vocabulary.
use super::*;

impl SimNode {
    /// Power-up or an NMT reset: boot-up message, then pre-operational. Both reset the communication
    /// objects (0x1016 consumer heartbeat off, 0x1017, PDO parameters); reset node (and a power cycle) every
    /// object, the 402 state machine and the encoder's zero.
    pub(super) fn boot(&mut self, communication_only: bool) {
        self.od.reset(&self.od_defaults, communication_only);
        self.consumer = HeartbeatConsumer::off();
        self.upload = None;
        self.pending_rpdo = None;
        if !communication_only {
            self.drive = Drive402::new();
            self.drive.set_sto(self.sto);
            self.drive.set_inhibit(self.quick_stop_input);
            self.drive.initialised();
            self.ramp_pm = None;
            self.master_fault = false;
            self.drive_zero_pending = true;
            if self.drive_fault_raised
                && self
                    .faults
                    .drive_fault
                    .is_some_and(|f| f.clears_at_ns.is_some_and(|c| self.sim_time_ns() < c))
            {
                self.raise_drive_fault();
            }
        }
        self.update_fault_present();
        self.push_frame(encode_heartbeat(self.node, NmtState::BootUp));
        self.nmt = NmtState::PreOperational;
        self.next_heartbeat_ns = None;
        self.refresh_status();
    }

    pub(super) fn is_master_heartbeat(&self, frame: &CanFrame) -> bool {
        self.consumer.producer().is_some_and(|p| {
            !frame.is_extended()
                && frame.id() == cob::HEARTBEAT + u32::from(p)
                && frame.len() == 1
                && NmtState::from_code(frame.data()[0]).is_some()
        })
    }

    pub(super) fn on_master_heartbeat(&mut self) {
        self.stats.master_heartbeats += 1;
        if self.consumer.on_heartbeat(self.now_ns) {
            // The master is back: the communication error is gone (a latched fault still needs a reset).
            let mut register = self.od.get(index::ERROR_REGISTER, 0) as u8 & !ERR_COMMUNICATION;
            if register == ERR_GENERIC && !self.drive.state().is_fault() {
                register = 0;
            }
            self.od.set(index::ERROR_REGISTER, 0, u32::from(register));
            self.emcy(0, register);
            self.update_fault_present();
        }
    }

    pub(super) fn on_nmt(&mut self, frame: &CanFrame) {
        let Ok((cmd, target)) = decode_nmt(frame) else {
            return;
        };
        if let NmtTarget::Node(n) = target
            && n != self.node
        {
            return;
        }
        self.nmt = match cmd {
            NmtCommand::Start => NmtState::Operational,
            NmtCommand::Stop => NmtState::Stopped,
            NmtCommand::EnterPreOperational => NmtState::PreOperational,
            NmtCommand::ResetNode => return self.boot(false),
            NmtCommand::ResetCommunication => return self.boot(true),
        };
    }

    pub(super) fn heartbeat(&mut self) {
        let hb_ns = u64::from(self.od.get(index::PRODUCER_HEARTBEAT, 0) as u16) * 1_000_000;
        if hb_ns == 0 {
            self.next_heartbeat_ns = None;
            return;
        }
        let now = self.now_ns;
        let next = *self.next_heartbeat_ns.get_or_insert(now + hb_ns);
        if now < next {
            return;
        }
        // Keep the producer's own grid; after a long gap restart it from now.
        self.next_heartbeat_ns = Some(if now - next >= hb_ns {
            now + hb_ns
        } else {
            next + hb_ns
        });
        let t = self.sim_time_ns();
        if self.faults.heartbeat_loss.is_some_and(|w| w.contains(t)) || !self.drive_online() {
            return;
        }
        self.stats.heartbeats += 1;
        self.push_frame(encode_heartbeat(self.node, self.nmt));
    }
}
