//! 1 kHz path. What the transports put on and took off the wire, as the loop saw it, for an MCAP recording:
//! every CAN frame in both directions (the SYNCs among them) and bus event, with the monotonic time the
//! loop sent or read it and the kernel's receive stamp; on EtherCAT each drive's process data out and in
//! with the exchange's working counter and DC system time (the SYNC0 reference).
//!
//! The transports write into one bounded lock-free queue (`crossbeam::queue::ArrayQueue`, allocated at
//! start-up) only while a recording asks for frames (`start`): otherwise a tap costs one relaxed atomic
//! load per frame. A full queue drops the frame and counts it (the recorder is behind), never waits. The
//! service side drains it (`pop`) and files each frame under the loop cycle it was stamped with
//! (`set_cycle`, written by the loop at the top of every cycle, before the transport's first frame).

use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicBool, AtomicU64};

use crossbeam::queue::ArrayQueue;

use crate::io::can::{CanErrorKind, CanFrame};

/// Frames the queue holds before it drops (about half a second of six axes on CAN).
pub const FRAME_TAP_QUEUE: usize = 16 * 1024;
/// Process-data bytes kept per drive and direction (sead's mapping: 17 in, 4 out).
pub const PDI_BYTES: usize = 24;

/// Which way a frame went, seen from sead.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    Tx,
    Rx,
}

impl Direction {
    pub fn name(self) -> &'static str {
        match self {
            Self::Tx => "tx",
            Self::Rx => "rx",
        }
    }
}

/// One drive's process data of one exchange (a copy; longer images are cut to `PDI_BYTES`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProcessData {
    pub axis: u8,
    len: u8,
    bytes: [u8; PDI_BYTES],
    /// The exchange's working counter (inputs only; 0 for outputs).
    pub working_counter: u16,
    /// The exchange's DC system time (ns since 2000; inputs only).
    pub dc_system_time_ns: Option<u64>,
}

impl ProcessData {
    pub fn new(axis: u8, data: &[u8], working_counter: u16, dc: Option<u64>) -> Self {
        let len = data.len().min(PDI_BYTES);
        let mut bytes = [0; PDI_BYTES];
        bytes[..len].copy_from_slice(&data[..len]);
        Self {
            axis,
            len: len as u8,
            bytes,
            working_counter,
            dc_system_time_ns: dc,
        }
    }

    pub fn data(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

/// What went by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wire {
    Can(CanFrame),
    /// An error frame or controller state the CAN interface reported.
    CanError(CanErrorKind),
    ProcessData(ProcessData),
}

/// One frame as the loop saw it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TappedFrame {
    /// The loop cycle it belongs to (`Sample::cycle`).
    pub cycle: u64,
    /// Monotonic clock (ns) when the loop sent it or read it.
    pub mono_ns: u64,
    /// The kernel's receive stamp where the transport has one (SocketCAN: CLOCK_REALTIME ns; in-process:
    /// the simulated clock).
    pub stamp_ns: Option<u64>,
    /// The bus index (`[[bus]]` order; 0 on EtherCAT).
    pub bus: u8,
    pub direction: Direction,
    pub wire: Wire,
}

/// The queue between the transports and the recorder.
pub struct FrameTap {
    queue: ArrayQueue<TappedFrame>,
    on: AtomicBool,
    cycle: AtomicU64,
    /// Monotonic ns of the loop's time 0 (its first grid point), to put frames on the loop's time line.
    origin_ns: AtomicU64,
    dropped: AtomicU64,
}

impl Default for FrameTap {
    fn default() -> Self {
        Self::new(FRAME_TAP_QUEUE)
    }
}

impl FrameTap {
    /// Allocates the queue (start-up only).
    pub fn new(capacity: usize) -> Self {
        Self {
            queue: ArrayQueue::new(capacity.max(1)),
            on: AtomicBool::new(false),
            cycle: AtomicU64::new(0),
            origin_ns: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        }
    }

    /// Frames are kept from now on (a recording started).
    pub fn start(&self) {
        self.dropped.store(0, Relaxed);
        self.on.store(true, Relaxed);
    }

    /// No more frames are kept; what is queued is left for `pop`/`clear`.
    pub fn stop(&self) {
        self.on.store(false, Relaxed);
    }

    pub fn is_on(&self) -> bool {
        self.on.load(Relaxed)
    }

    /// The loop, at the top of each cycle: the frames from here on are this cycle's.
    pub fn set_cycle(&self, cycle: u64) {
        self.cycle.store(cycle, Relaxed);
    }

    /// The loop, once before its first cycle: the monotonic time of its time 0.
    pub fn set_origin_ns(&self, origin: u64) {
        self.origin_ns.store(origin, Relaxed);
    }

    pub fn origin_ns(&self) -> u64 {
        self.origin_ns.load(Relaxed)
    }

    /// Keep one frame if a recording asks for frames; never blocks, never allocates.
    #[inline]
    pub fn put(
        &self,
        mono_ns: u64,
        stamp_ns: Option<u64>,
        bus: u8,
        direction: Direction,
        wire: Wire,
    ) {
        if !self.on.load(Relaxed) {
            return;
        }
        let f = TappedFrame {
            cycle: self.cycle.load(Relaxed),
            mono_ns,
            stamp_ns,
            bus,
            direction,
            wire,
        };
        if self.queue.push(f).is_err() {
            self.dropped.fetch_add(1, Relaxed);
        }
    }

    pub fn pop(&self) -> Option<TappedFrame> {
        self.queue.pop()
    }

    /// Throw away what is queued (a recording ended before it was drained).
    pub fn clear(&self) {
        while self.queue.pop().is_some() {}
    }

    /// Frames dropped since `start` because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sync() -> Wire {
        Wire::Can(CanFrame::new(0x80, &[]).expect("frame"))
    }

    #[test]
    fn nothing_is_kept_until_started_or_after_stopped() {
        let tap = FrameTap::new(8);
        tap.put(1, None, 0, Direction::Tx, sync());
        assert_eq!(tap.pop(), None);
        tap.start();
        tap.set_cycle(7);
        tap.put(2, Some(3), 1, Direction::Rx, sync());
        tap.stop();
        tap.put(4, None, 0, Direction::Tx, sync());
        let f = tap.pop().expect("one frame");
        assert_eq!(
            (f.cycle, f.mono_ns, f.stamp_ns, f.bus, f.direction),
            (7, 2, Some(3), 1, Direction::Rx)
        );
        assert_eq!(tap.pop(), None);
    }

    #[test]
    fn a_full_queue_drops_and_counts_the_newest() {
        let tap = FrameTap::new(2);
        tap.start();
        for t in 0..5 {
            tap.put(t, None, 0, Direction::Tx, sync());
        }
        assert_eq!(tap.dropped(), 3);
        assert_eq!(tap.pop().map(|f| f.mono_ns), Some(0));
        assert_eq!(tap.pop().map(|f| f.mono_ns), Some(1));
        tap.start();
        assert_eq!(tap.dropped(), 0, "a new recording counts its own drops");
    }

    #[test]
    fn process_data_keeps_its_bytes_and_cuts_longer_images() {
        let p = ProcessData::new(2, &[1, 2, 3], 3, Some(9));
        assert_eq!(p.data(), &[1, 2, 3]);
        let long = [0xAB; PDI_BYTES + 5];
        assert_eq!(ProcessData::new(0, &long, 0, None).data().len(), PDI_BYTES);
    }
}
