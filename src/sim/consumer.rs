//! The drive's heartbeat consumer (CiA 301, object 0x1016:1): it watches one producer, the master.
//!
//! Monitoring starts with the first heartbeat received after the entry is configured with a non-zero time
//! (a producer that never starts is not caught here, as on a real device); from then on each heartbeat of
//! that producer renews it, and silence longer than the consumer time is a timeout, reported once. A
//! heartbeat after a timeout resumes monitoring. A boot-up message (state 0) counts as a heartbeat: a
//! master that announces itself and then falls silent still times out. Pure: the time is passed in (ns on the
//! node's clock, not SYNC), and the owner asks for the next deadline so that it can process it at its exact
//! time.

/// Where monitoring stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConsumerState {
    /// 0x1016:1 time is 0.
    Off,
    /// Configured; no heartbeat from the producer yet.
    Waiting,
    /// Monitoring: the last heartbeat came at `last_ns`.
    Active { last_ns: u64 },
    /// The producer fell silent; the timeout has been reported.
    TimedOut { at_ns: u64 },
}

/// One consumer heartbeat entry and its monitoring.
#[derive(Clone, Copy, Debug)]
pub struct HeartbeatConsumer {
    producer: u8,
    timeout_ns: u64,
    state: ConsumerState,
}

impl Default for HeartbeatConsumer {
    fn default() -> Self {
        Self::off()
    }
}

impl HeartbeatConsumer {
    pub const fn off() -> Self {
        Self {
            producer: 0,
            timeout_ns: 0,
            state: ConsumerState::Off,
        }
    }

    /// A new 0x1016:1 entry: node id and time (ms); time 0 switches monitoring off. Any change of the entry
    /// restarts monitoring (it waits for the next heartbeat).
    pub fn configure(&mut self, producer: u8, time_ms: u16) {
        self.producer = producer;
        self.timeout_ns = u64::from(time_ms) * 1_000_000;
        self.state = if time_ms == 0 {
            ConsumerState::Off
        } else {
            ConsumerState::Waiting
        };
    }

    pub fn state(&self) -> ConsumerState {
        self.state
    }

    /// The node id whose heartbeat (COB-ID 0x700 + id) is watched; `None` when off.
    pub fn producer(&self) -> Option<u8> {
        (self.state != ConsumerState::Off).then_some(self.producer)
    }

    /// A heartbeat of the producer at `now_ns`. Returns true when it ends a timeout (monitoring resumes).
    pub fn on_heartbeat(&mut self, now_ns: u64) -> bool {
        let resumed = matches!(self.state, ConsumerState::TimedOut { .. });
        if self.state != ConsumerState::Off {
            self.state = ConsumerState::Active { last_ns: now_ns };
        }
        resumed
    }

    /// When the running monitoring will time out unless a heartbeat comes first.
    pub fn deadline_ns(&self) -> Option<u64> {
        match self.state {
            ConsumerState::Active { last_ns } => Some(last_ns.saturating_add(self.timeout_ns)),
            _ => None,
        }
    }

    /// The deadline has passed: latch the timeout (at the deadline's time). Returns true the first time.
    pub fn expire(&mut self, now_ns: u64) -> bool {
        match self.deadline_ns() {
            Some(d) if now_ns >= d => {
                self.state = ConsumerState::TimedOut { at_ns: d };
                true
            }
            _ => false,
        }
    }

    pub fn timed_out(&self) -> bool {
        matches!(self.state, ConsumerState::TimedOut { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_at_the_first_heartbeat_and_times_out_once() {
        let mut c = HeartbeatConsumer::off();
        assert_eq!(c.producer(), None);
        c.configure(0x7F, 50);
        assert_eq!(c.producer(), Some(0x7F));
        // Waiting: no deadline however long the producer is silent.
        assert_eq!(c.deadline_ns(), None);
        assert!(!c.expire(u64::MAX));
        assert!(!c.on_heartbeat(1_000_000));
        assert_eq!(c.deadline_ns(), Some(51_000_000));
        assert!(!c.expire(50_999_999));
        assert!(!c.on_heartbeat(10_000_000));
        assert!(!c.expire(59_999_999));
        assert!(c.expire(60_000_000));
        assert_eq!(c.state(), ConsumerState::TimedOut { at_ns: 60_000_000 });
        assert!(!c.expire(70_000_000), "reported once");
        assert!(c.on_heartbeat(80_000_000), "a heartbeat resumes monitoring");
        assert_eq!(c.deadline_ns(), Some(130_000_000));
        c.configure(0x7F, 0);
        assert_eq!(c.state(), ConsumerState::Off);
        assert!(!c.on_heartbeat(1));
        assert_eq!(c.deadline_ns(), None);
    }
}
