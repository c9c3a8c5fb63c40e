//! 1 kHz path (written by the loop, read after the run). What `sead bench-loop` measures beyond the loop's
//! own status: wake latency counted the way cyclictest counts it, and compute without the simulator's share.

use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicU32, AtomicU64};

use crate::rt::histogram::Histogram;

/// Whole microseconds of a cyclictest histogram (`-h`); later values count as overflows, as there.
const WAKE_US_BUCKETS: usize = 1024;

/// Wake latency counted the way cyclictest counts it: truncated to whole µs, one bucket per µs, so that
/// `scripts/rt-bench.sh` reads both programs' percentiles with the same rule. Single writer (the loop).
#[derive(Debug)]
pub struct WakeUsHistogram {
    counts: [AtomicU32; WAKE_US_BUCKETS],
    overflows: AtomicU64,
    max_us: AtomicU64,
}

impl Default for WakeUsHistogram {
    fn default() -> Self {
        Self {
            counts: [const { AtomicU32::new(0) }; WAKE_US_BUCKETS],
            overflows: AtomicU64::new(0),
            max_us: AtomicU64::new(0),
        }
    }
}

impl WakeUsHistogram {
    pub fn record(&self, ns: u64) {
        let us = ns / 1000;
        match self.counts.get(us as usize) {
            Some(c) => c.store(c.load(Relaxed).saturating_add(1), Relaxed),
            None => self
                .overflows
                .store(self.overflows.load(Relaxed) + 1, Relaxed),
        }
        if us > self.max_us.load(Relaxed) {
            self.max_us.store(us, Relaxed);
        }
    }

    fn reset(&self) {
        for c in &self.counts {
            c.store(0, Relaxed);
        }
        self.overflows.store(0, Relaxed);
        self.max_us.store(0, Relaxed);
    }

    pub fn max_us(&self) -> u64 {
        self.max_us.load(Relaxed)
    }

    /// The first bucket (µs) where the running count reaches `p` of all samples, overflows included;
    /// the max when that lies among the overflows (rt-bench.sh's rule for cyclictest's histogram).
    pub fn percentile_us(&self, p: f64) -> u64 {
        let counts = self.counts.iter().map(|c| u64::from(c.load(Relaxed)));
        let total: u64 = counts.clone().sum::<u64>() + self.overflows.load(Relaxed);
        let need = p * total as f64;
        let mut cum = 0;
        for (us, c) in counts.enumerate() {
            cum += c;
            if cum as f64 >= need {
                return us as u64;
            }
        }
        self.max_us()
    }
}

/// What `sead bench-loop` measures beyond the loop's own status, reset with it at the end of warm-up.
#[derive(Debug, Default)]
pub struct Probe {
    /// ns spent inside the bus's `send` so far (the embedded simulator's drive, sensor board and plant
    /// step run there in lockstep); added by the bus wrapper on the loop thread.
    pub bus_send_ns: AtomicU64,
    /// Compute time minus the time inside `send`: sead's own work per cycle.
    pub own_compute: Histogram,
    pub wake_us: WakeUsHistogram,
    /// Start the grid at a whole multiple of the period plus this phase (ns) instead of one period from
    /// now: `rt-bench.sh` runs cyclictest `--secaligned` (phase 0) beside it without the two waking together.
    pub grid_phase_ns: Option<u64>,
}

impl Probe {
    pub(crate) fn reset(&self) {
        self.own_compute.reset();
        self.wake_us.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wake_histogram_counts_like_cyclictest() {
        let h = WakeUsHistogram::default();
        // 98 samples at 20.9 µs (counted as 20), one at 31.999 µs (31), one beyond the buckets.
        for _ in 0..98 {
            h.record(20_900);
        }
        h.record(31_999);
        h.record(5_000_000);
        assert_eq!(h.percentile_us(0.50), 20);
        assert_eq!(h.percentile_us(0.98), 20);
        assert_eq!(h.percentile_us(0.99), 31);
        // The last sample is an overflow: the max stands in for it.
        assert_eq!(h.percentile_us(1.0), 5000);
        assert_eq!(h.max_us(), 5000);
        h.reset();
        assert_eq!((h.percentile_us(0.99), h.max_us()), (0, 0));
    }
}
