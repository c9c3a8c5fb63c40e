//! 1 kHz path. Heartbeat consumer (timeout → dead), stepped with the time passed in.

use super::nmt::NmtState;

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
}
