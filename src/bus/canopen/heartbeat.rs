//! Heartbeat consumer (timeout → dead) and SYNC producer, both stepped with the time passed in.

use super::nmt::{NmtState, encode_sync};
use crate::bus::Outbox;

/// Watches one producer's heartbeat. Not armed until [`arm`](Self::arm): before the producer time is
/// configured a silent node is not an error.
#[derive(Clone, Copy, Debug)]
pub struct HeartbeatConsumer {
    timeout_ns: u64,
    armed_at_ns: Option<u64>,
    last_ns: Option<u64>,
    state: Option<NmtState>,
}

impl HeartbeatConsumer {
    pub fn new(timeout_ns: u64) -> Self {
        Self {
            timeout_ns,
            armed_at_ns: None,
            last_ns: None,
            state: None,
        }
    }

    /// Starts the timeout clock at `now_ns` (the producer gets one full timeout to speak).
    pub fn arm(&mut self, now_ns: u64) {
        self.armed_at_ns = Some(now_ns);
    }

    pub fn is_armed(&self) -> bool {
        self.armed_at_ns.is_some()
    }

    pub fn on_heartbeat(&mut self, state: NmtState, now_ns: u64) {
        self.last_ns = Some(now_ns);
        self.state = Some(state);
    }

    /// Last reported NMT state.
    pub fn state(&self) -> Option<NmtState> {
        self.state
    }

    /// False once armed and no heartbeat came within the timeout.
    pub fn is_alive(&self, now_ns: u64) -> bool {
        let Some(armed) = self.armed_at_ns else {
            return true;
        };
        let since = self.last_ns.map_or(armed, |l| l.max(armed));
        now_ns.saturating_sub(since) <= self.timeout_ns
    }
}

/// Emits SYNC on a fixed period (for callers that do not send SYNC themselves on their cycle grid).
#[derive(Clone, Copy, Debug)]
pub struct SyncProducer {
    period_ns: u64,
    next_ns: Option<u64>,
}

impl SyncProducer {
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            next_ns: None,
        }
    }

    /// Pushes a SYNC when one is due; after a stall it skips the missed ones rather than bursting.
    pub fn poll<const N: usize>(&mut self, now_ns: u64, out: &mut Outbox<N>) -> bool {
        let due = self.next_ns.is_none_or(|n| now_ns >= n);
        if !due {
            return false;
        }
        let mut next = self
            .next_ns
            .unwrap_or(now_ns)
            .saturating_add(self.period_ns);
        if next <= now_ns {
            next = now_ns.saturating_add(self.period_ns);
        }
        self.next_ns = Some(next);
        out.push(encode_sync())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heartbeat_times_out_only_when_armed() {
        let mut hb = HeartbeatConsumer::new(100);
        assert!(hb.is_alive(1_000_000));
        hb.arm(1000);
        assert!(hb.is_alive(1100));
        assert!(!hb.is_alive(1101));
        hb.on_heartbeat(NmtState::Operational, 1150);
        assert!(hb.is_alive(1250));
        assert!(!hb.is_alive(1251));
        assert_eq!(hb.state(), Some(NmtState::Operational));
    }

    #[test]
    fn sync_on_period_without_bursts() {
        let mut s = SyncProducer::new(1000);
        let mut out = Outbox::<8>::new();
        assert!(s.poll(0, &mut out));
        assert!(!s.poll(999, &mut out));
        assert!(s.poll(1000, &mut out));
        // A long stall gives one SYNC, not five.
        assert!(s.poll(6500, &mut out));
        assert!(!s.poll(6600, &mut out));
        assert!(s.poll(7500, &mut out));
        assert_eq!(out.len(), 4);
        assert!(out.frames().iter().all(|f| f.id() == 0x080 && f.is_empty()));
    }
}
