//! 1 kHz path. An in-process bus: two endpoints joined by fixed-capacity lock-free queues, for unit tests and
//! the daemon's embedded simulator. Each frame is stamped with a simulated clock the owner sets; both
//! endpoints share that clock. Frames sent on one endpoint are received on the other, never on the sender
//! itself.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam::queue::ArrayQueue;

use super::{Bus, BusError, BusEvent, CanErrorKind, CanFrame, Received};

pub struct InProcBus {
    rx: Arc<ArrayQueue<Received>>,
    tx: Arc<ArrayQueue<Received>>,
    clock_ns: Arc<AtomicU64>,
}

impl InProcBus {
    /// Two connected endpoints, each direction holding at most `capacity` events.
    pub fn pair(capacity: usize) -> (Self, Self) {
        let a_to_b = Arc::new(ArrayQueue::new(capacity.max(1)));
        let b_to_a = Arc::new(ArrayQueue::new(capacity.max(1)));
        let clock = Arc::new(AtomicU64::new(0));
        (
            Self {
                rx: Arc::clone(&b_to_a),
                tx: Arc::clone(&a_to_b),
                clock_ns: Arc::clone(&clock),
            },
            Self {
                rx: a_to_b,
                tx: b_to_a,
                clock_ns: clock,
            },
        )
    }

    /// Sets the simulated time stamped on frames sent from now on (by either endpoint).
    pub fn set_now_ns(&self, now_ns: u64) {
        self.clock_ns.store(now_ns, Ordering::Relaxed);
    }

    pub fn now_ns(&self) -> u64 {
        self.clock_ns.load(Ordering::Relaxed)
    }

    /// Delivers an error event to the peer, as a controller's error frame would.
    pub fn inject_error(&self, kind: CanErrorKind) -> Result<(), BusError> {
        self.deliver(BusEvent::Error(kind))
    }

    /// Events waiting to be received on this endpoint.
    pub fn pending(&self) -> usize {
        self.rx.len()
    }

    fn deliver(&self, event: BusEvent) -> Result<(), BusError> {
        self.tx
            .push(Received {
                event,
                timestamp_ns: Some(self.now_ns()),
            })
            .map_err(|_| BusError::TxFull)
    }
}

impl Bus for InProcBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.deliver(BusEvent::Frame(*frame))
    }

    fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
        Ok(self.rx.pop())
    }

    /// Returns at once when something is queued; otherwise yields until the peer (on another thread) sends
    /// or `timeout` passes.
    fn wait(&mut self, timeout: Duration) -> Result<bool, BusError> {
        if !self.rx.is_empty() {
            return Ok(true);
        }
        if timeout.is_zero() {
            return Ok(false);
        }
        // `checked_add`: a timeout too long for an `Instant` (Duration::MAX) means "until something comes".
        let deadline = Instant::now().checked_add(timeout);
        while deadline.is_none_or(|d| Instant::now() < d) {
            if !self.rx.is_empty() {
                return Ok(true);
            }
            std::thread::yield_now();
        }
        Ok(!self.rx.is_empty())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_cross_with_timestamps_and_overflow_is_reported() {
        let (mut a, mut b) = InProcBus::pair(2);
        let f = CanFrame::new(0x181, &[1, 2]).unwrap();
        a.set_now_ns(1234);
        a.send(&f).unwrap();
        assert_eq!(a.try_recv().unwrap(), None);
        assert!(b.wait(Duration::ZERO).unwrap());
        let r = b.try_recv().unwrap().unwrap();
        assert_eq!(r.event, BusEvent::Frame(f));
        assert_eq!(r.timestamp_ns, Some(1234));
        a.send(&f).unwrap();
        a.send(&f).unwrap();
        assert!(matches!(a.send(&f), Err(BusError::TxFull)));
        b.inject_error(CanErrorKind::BusOff).unwrap();
        assert_eq!(
            a.try_recv().unwrap().map(|r| r.event),
            Some(BusEvent::Error(CanErrorKind::BusOff))
        );
        assert!(!a.wait(Duration::from_micros(10)).unwrap());
    }

    #[test]
    fn waiting_without_bound_returns_when_the_peer_sends() {
        let (mut a, mut b) = InProcBus::pair(2);
        let peer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(5));
            b.send(&CanFrame::new(0x080, &[]).unwrap()).unwrap();
        });
        assert!(a.wait(Duration::MAX).unwrap());
        peer.join().unwrap();
    }
}
