//! Service side. systemd notification logic: READY=1 once the loop runs, WATCHDOG=1 only while the loop makes
//! progress, STOPPING=1 at the end. The decisions are pure; `send` is the thin edge to sd-notify.

/// What to tell systemd at one check.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Notices {
    pub ready: bool,
    pub watchdog: bool,
}

/// Remembers what was said and the cycle count at the last check.
#[derive(Clone, Copy, Debug, Default)]
pub struct Notifier {
    ready_sent: bool,
    last_cycles: Option<u64>,
}

impl Notifier {
    /// Called periodically (more often than WatchdogSec/2) with the loop's state.
    pub fn check(&mut self, loop_running: bool, cycles: u64) -> Notices {
        let ready = loop_running && !self.ready_sent;
        self.ready_sent |= ready;
        let progressed = self.last_cycles.is_some_and(|c| cycles > c);
        self.last_cycles = Some(cycles);
        Notices {
            ready,
            watchdog: loop_running && progressed,
        }
    }
}

/// Send the notices (a no-op outside systemd, where NOTIFY_SOCKET is unset).
pub fn send(n: Notices) {
    use sd_notify::NotifyState;
    if n.ready {
        let _ = sd_notify::notify(&[NotifyState::Ready]);
    }
    if n.watchdog {
        let _ = sd_notify::notify(&[NotifyState::Watchdog]);
    }
}

pub fn stopping() {
    let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ready_once_after_the_loop_runs() {
        let mut n = Notifier::default();
        assert!(!n.check(false, 0).ready);
        assert!(n.check(true, 1).ready);
        assert!(!n.check(true, 50).ready);
    }

    #[test]
    fn watchdog_only_while_cycles_advance() {
        let mut n = Notifier::default();
        assert!(
            !n.check(true, 10).watchdog,
            "no earlier count to compare with"
        );
        assert!(n.check(true, 110).watchdog);
        assert!(
            !n.check(true, 110).watchdog,
            "a stalled loop starves the watchdog"
        );
        assert!(n.check(true, 111).watchdog);
        assert!(
            !n.check(false, 500).watchdog,
            "a finished loop is not progress"
        );
    }
}
