//! 1 kHz path. The frames to send: a [`FixedVec`] filled by the sans-IO state machines' `poll` and drained
//! by the caller into a [`Bus`]. No allocation after construction.

use super::{Bus, BusError, CanFrame};
use crate::fixed::FixedVec;

/// At most `N` frames waiting to be sent.
pub type Outbox<const N: usize> = FixedVec<CanFrame, N>;

impl<const N: usize> FixedVec<CanFrame, N> {
    pub fn frames(&self) -> &[CanFrame] {
        self.as_slice()
    }

    /// Sends every queued frame on `bus` in order, then clears; stops at the first error, keeping the rest.
    pub fn flush_to<B: Bus + ?Sized>(&mut self, bus: &mut B) -> Result<(), BusError> {
        let mut sent = 0;
        let result = loop {
            let Some(frame) = self.get(sent) else {
                break Ok(());
            };
            if let Err(e) = bus.send(frame) {
                break Err(e);
            }
            sent += 1;
        };
        self.remove_front(sent);
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_order_and_counts_overflow() {
        let mut o = Outbox::<2>::new();
        let a = CanFrame::new(1, &[1]).unwrap();
        let b = CanFrame::new(2, &[2]).unwrap();
        assert!(o.push(a) && o.push(b));
        assert!(!o.push(a));
        assert_eq!(o.frames(), &[a, b]);
        assert_eq!(o.dropped(), 1);
        o.clear();
        assert!(o.is_empty());
    }
}
