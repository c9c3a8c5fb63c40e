//! A line of emulated ESCs on one wire, as SubDevices are cabled in a real segment: a frame passes
//! through every ESC in order, each processing it in place (its own datagrams, working-counter increments,
//! its part of the logical image; auto-increment addresses counting positions), and the last returns it.
//! Every ESC but the last shows port 1 open (`Esc::set_downstream`), so a MainDevice's topology scan sees
//! a line. A frame one ESC loses (a fault) gets no reply, whatever the ESCs before it did with it.
//!
//! Architecture invariant: no clock, no socket, no allocation after `new`.

use super::{Esc, EscApplication, FrameError};

/// ESCs in cable order (position 0 first).
#[derive(Debug)]
pub struct Line<A> {
    escs: Vec<Esc<A>>,
}

impl<A: EscApplication> Line<A> {
    /// `None` without an ESC (a wire with nothing on it answers nothing).
    pub fn new(mut escs: Vec<Esc<A>>) -> Option<Self> {
        let last = escs.len().checked_sub(1)?;
        for (k, esc) in escs.iter_mut().enumerate() {
            esc.set_downstream(k < last);
        }
        Some(Self { escs })
    }

    pub fn len(&self) -> usize {
        self.escs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.escs.is_empty()
    }

    /// The ESC at `position` (0 = the first after the MainDevice).
    pub fn esc(&self, position: usize) -> Option<&Esc<A>> {
        self.escs.get(position)
    }

    pub fn esc_mut(&mut self, position: usize) -> Option<&mut Esc<A>> {
        self.escs.get_mut(position)
    }

    pub fn iter(&self) -> impl Iterator<Item = &Esc<A>> {
        self.escs.iter()
    }

    /// The frame through every ESC in order; `Ok(n)`: the last one sends `frame[..n]` back.
    pub fn process_frame(&mut self, frame: &mut [u8], now_ns: u64) -> Result<usize, FrameError> {
        let mut len = frame.len();
        for esc in &mut self.escs {
            len = esc.process_frame(&mut frame[..len], now_ns)?;
        }
        Ok(len)
    }

    /// Every ESC's timers (SM watchdog, SYNC0, SII busy).
    pub fn poll(&mut self, now_ns: u64) {
        for esc in &mut self.escs {
            esc.poll(now_ns);
        }
    }

    /// The earliest next SYNC0 of any ESC.
    pub fn next_sync0_ns(&self) -> Option<u64> {
        self.escs.iter().filter_map(Esc::next_sync0_ns).min()
    }
}
