//! A fixed-capacity list of frames to send, filled by the sans-IO state machines' `poll` and drained by the
//! caller into a [`Bus`](super::Bus). No allocation after construction.

use super::CanFrame;

#[derive(Clone, Debug)]
pub struct Outbox<const N: usize> {
    frames: [CanFrame; N],
    len: usize,
    dropped: u64,
}

impl<const N: usize> Default for Outbox<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Outbox<N> {
    pub fn new() -> Self {
        Self {
            frames: [CanFrame::std_from_parts(0, &[]); N],
            len: 0,
            dropped: 0,
        }
    }

    /// Appends `frame`; when full the frame is dropped, counted, and `false` returned.
    pub fn push(&mut self, frame: CanFrame) -> bool {
        if self.len == N {
            self.dropped += 1;
            return false;
        }
        self.frames[self.len] = frame;
        self.len += 1;
        true
    }

    pub fn frames(&self) -> &[CanFrame] {
        &self.frames[..self.len]
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Frames lost to a full outbox since construction.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Sends every queued frame on `bus` in order, then clears; stops at the first error, keeping the rest.
    pub fn flush_to<B: super::Bus + ?Sized>(&mut self, bus: &mut B) -> Result<(), super::BusError> {
        let mut sent = 0;
        let result = loop {
            if sent == self.len {
                break Ok(());
            }
            if let Err(e) = bus.send(&self.frames[sent]) {
                break Err(e);
            }
            sent += 1;
        };
        self.frames.copy_within(sent..self.len, 0);
        self.len -= sent;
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
