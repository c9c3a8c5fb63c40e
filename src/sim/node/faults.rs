//! The node's faults: the `[faults]` schedule serviced each period, the drive faults and EMCYs it raises,
//! and its reaction to losing the master (consumer heartbeat timeout → 0x6007).

// A part of the node: it shares the node's state and vocabulary.
use super::*;

impl SimNode {
    /// The master's heartbeat did not come in time (`at_ns`, on the node's clock).
    pub(super) fn on_consumer_timeout(&mut self, at_ns: u64) {
        self.consumer.expire(at_ns);
        self.stats.consumer_timeouts += 1;
        if self.timing == Timing::Lockstep && !self.unsynced {
            // Nobody clocks the plant now: it goes on the node's clock from the last SYNC, the steps before
            // the timeout with what the drive applied then.
            self.unsynced = true;
            self.next_step_ns = self.last_sync_ns.map_or(at_ns, |t| t + self.period_ns);
            while self.next_step_ns < at_ns {
                self.stats.unsynced_steps += 1;
                self.event_ns = self.next_step_ns;
                self.step_plant();
                self.next_step_ns += self.period_ns;
            }
        }
        self.event_ns = at_ns;
        self.abort_connection(EMCY_HEARTBEAT);
    }

    /// The drive lost its master (consumer heartbeat timeout, bus-off): EMCY `code` and the reaction 0x6007
    /// names.
    pub(super) fn abort_connection(&mut self, code: u16) {
        // A lost master's last command is never actuated.
        self.pending_rpdo = None;
        let register =
            self.od.get(index::ERROR_REGISTER, 0) as u8 | ERR_GENERIC | ERR_COMMUNICATION;
        self.od.set(index::ERROR_REGISTER, 0, u32::from(register));
        self.emcy(code, register);
        match self.od.get(index::ABORT_CONNECTION_OPTION, 0) as u16 as i16 {
            abort_connection::FAULT => {
                self.master_fault = true;
                self.od.set(index::ERROR_CODE, 0, u32::from(code));
                self.drive.raise_fault();
            }
            abort_connection::DISABLE_VOLTAGE => self.drive.command(Command::DisableVoltage),
            abort_connection::QUICK_STOP => self.drive.command(Command::QuickStop),
            _ => {}
        }
        self.update_fault_present();
        self.refresh_status();
    }

    /// A fault reset can leave `Fault` only once every fault condition is gone: an injected drive fault with
    /// a duration, a lost master after the 0x6007 "fault" reaction.
    pub(super) fn update_fault_present(&mut self) {
        let t = self.sim_time_ns();
        let injected = self.drive_fault_raised
            && self
                .faults
                .drive_fault
                .is_some_and(|f| f.clears_at_ns.is_some_and(|c| t < c));
        let master = self.master_fault && (self.consumer.timed_out() || self.bus_off);
        self.drive.set_fault_present(injected || master);
    }

    pub(super) fn service_faults(&mut self) {
        let t = self.sim_time_ns();
        if let Some(f) = self.faults.drive_fault
            && !self.drive_fault_raised
            && t >= f.at_ns
        {
            self.drive_fault_raised = true;
            self.raise_drive_fault();
        }
        // Without a duration the condition is gone at once and the fault stays latched until reset.
        self.update_fault_present();
        if let Some(r) = self.faults.drive_reboot {
            if !self.drive_rebooted && t >= r.at_ns {
                // Power lost: no torque, nothing on the bus until it boots.
                self.drive_rebooted = true;
                self.drive_down = true;
                self.drive = Drive402::new();
                self.consumer = HeartbeatConsumer::off();
                self.upload = None;
                self.refresh_status();
            }
            if self.drive_down && t >= r.up_ns {
                self.drive_down = false;
                self.boot(false);
            }
        }
        if let Some(w) = self.faults.sto {
            let active = w.contains(t);
            if active != self.sto {
                self.sto = active;
                self.drive.set_sto(active);
                self.refresh_status();
            }
        }
        if let Some(w) = self.faults.quick_stop {
            let active = w.contains(t);
            if active != self.quick_stop_input {
                self.quick_stop_input = active;
                self.drive.set_inhibit(active);
                if active {
                    self.drive.command(Command::QuickStop);
                }
                self.refresh_status();
            }
        }
        if let Some(r) = self.faults.sensor_reboot {
            if !self.sensor_rebooted && t >= r.at_ns {
                self.sensor_rebooted = true;
                self.sensor_down = true;
            }
            if self.sensor_down && t >= r.up_ns {
                self.sensor_down = false;
                self.sensor_counter = 0;
                self.sensor_zero_pending = true;
                self.frozen = None;
            }
        }
        if let Some(w) = self.faults.bus_off {
            let active = w.contains(t);
            if active && !self.bus_off {
                // Off the bus: the EMCY of the reaction cannot go out; the reaction itself happens.
                self.bus_off = true;
                self.upload = None;
                self.abort_connection(EMCY_BUS_OFF_RECOVERED);
            } else if !active && self.bus_off {
                self.bus_off = false;
                let register = self.od.get(index::ERROR_REGISTER, 0) as u8;
                self.emcy(EMCY_BUS_OFF_RECOVERED, register);
                self.update_fault_present();
            }
        }
        if let Some(b) = self.faults.error_frames
            && !self.error_burst_sent
            && t >= b.at_ns
        {
            self.error_burst_sent = true;
            for _ in 0..b.count {
                self.stats.error_frames += 1;
                self.push(SimOutput::Error(b.kind));
            }
        }
    }

    pub(super) fn raise_drive_fault(&mut self) {
        let Some(f) = self.faults.drive_fault else {
            return;
        };
        self.drive.raise_fault();
        let register = 0x01
            | match f.code >> 12 {
                0x2 => 0x02, // current
                0x3 => 0x04, // voltage
                0x4 => 0x08, // temperature
                _ => 0x00,
            };
        self.od.set(index::ERROR_CODE, 0, u32::from(f.code));
        self.od.set(index::ERROR_REGISTER, 0, register);
        self.emcy(f.code, register as u8);
        self.refresh_status();
    }

    pub(super) fn emcy(&mut self, code: u16, register: u8) {
        if self.nmt == NmtState::Stopped {
            return;
        }
        self.stats.emcys += 1;
        let e = Emcy {
            code,
            register,
            manufacturer: [0; 5],
        };
        self.push_frame(e.encode(self.node));
    }
}
