//! 1 kHz path (written by the loop; read by the service side). A fixed-size latency histogram (log-linear
//! buckets, 32 per octave, about 3 % resolution, no allocation). One writer (the real-time loop) records with
//! plain atomic loads and stores, no lock and no read-modify-write; any thread reads percentiles at any time
//! (a reading taken mid-update is off by at most one sample).

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

const SUB: u64 = 64;
const HALF: u64 = SUB / 2;
/// Enough buckets for values up to 2^40 ns (about 18 minutes).
const BUCKETS: usize = 64 + 35 * 32;

#[derive(Debug)]
pub struct Histogram {
    counts: [AtomicU64; BUCKETS],
    total: AtomicU64,
    max_ns: AtomicU64,
}

/// Percentiles in microseconds (as `status` reports them: one representation).
pub use sead_wire::Percentiles;

fn bucket(v: u64) -> usize {
    if v < SUB {
        return v as usize;
    }
    let msb = u64::from(63 - v.leading_zeros());
    let shift = msb - 5;
    let idx = SUB + (shift - 1) * HALF + ((v >> shift) - HALF);
    (idx as usize).min(BUCKETS - 1)
}

/// Largest value that falls in bucket `idx`.
fn upper(idx: usize) -> u64 {
    let idx = idx as u64;
    if idx < SUB {
        return idx;
    }
    let shift = (idx - SUB) / HALF + 1;
    let mant = (idx - SUB) % HALF + HALF;
    ((mant + 1) << shift) - 1
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            counts: [const { AtomicU64::new(0) }; BUCKETS],
            total: AtomicU64::new(0),
            max_ns: AtomicU64::new(0),
        }
    }
}

impl Histogram {
    /// Record one sample (ns). Single writer: call from one thread only.
    pub fn record(&self, ns: u64) {
        let c = &self.counts[bucket(ns)];
        c.store(c.load(Relaxed) + 1, Relaxed);
        self.total.store(self.total.load(Relaxed) + 1, Relaxed);
        if ns > self.max_ns.load(Relaxed) {
            self.max_ns.store(ns, Relaxed);
        }
    }

    /// Forget every sample (single writer: the recording thread only, e.g. after a warm-up).
    pub fn reset(&self) {
        for c in &self.counts {
            c.store(0, Relaxed);
        }
        self.total.store(0, Relaxed);
        self.max_ns.store(0, Relaxed);
    }

    pub fn count(&self) -> u64 {
        self.total.load(Relaxed)
    }

    /// The smallest recorded-bucket bound below which a fraction `q` of samples lie (ns), never above the max.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        let total = self.count();
        let max = self.max_ns.load(Relaxed);
        if total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c.load(Relaxed);
            if seen >= rank {
                return upper(i).min(max);
            }
        }
        max
    }

    pub fn percentiles(&self) -> Percentiles {
        let us = |ns: u64| ns as f64 / 1e3;
        Percentiles {
            p50: us(self.quantile_ns(0.5)),
            p99: us(self.quantile_ns(0.99)),
            p999: us(self.quantile_ns(0.999)),
            max: us(self.max_ns.load(Relaxed)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn exact_below_64ns_and_percentiles_of_a_ramp() {
        let h = Histogram::default();
        for v in 1..=1000u64 {
            h.record(v * 1000);
        }
        let p = h.percentiles();
        assert!((p.p50 - 500.0).abs() / 500.0 < 0.035, "{p:?}");
        assert!((p.p99 - 990.0).abs() / 990.0 < 0.035, "{p:?}");
        assert_eq!(p.max, 1000.0);
        assert_eq!(Histogram::default().percentiles(), Percentiles::default());
        let small = Histogram::default();
        small.record(7);
        assert_eq!(small.quantile_ns(0.5), 7);
        h.reset();
        assert_eq!((h.count(), h.percentiles()), (0, Percentiles::default()));
    }

    proptest! {
        #[test]
        fn buckets_are_monotone_and_bound_their_values(v in 0u64..(1u64 << 40)) {
            let b = bucket(v);
            prop_assert!(upper(b) >= v);
            prop_assert!(b == 0 || upper(b - 1) < v);
            prop_assert!((upper(b) - v) as f64 <= v as f64 / 31.0 + 1.0);
        }

        #[test]
        fn quantiles_are_within_resolution(mut vs in prop::collection::vec(0u64..10_000_000, 1..500), q in 0.0f64..1.0) {
            let h = Histogram::default();
            for &v in &vs { h.record(v); }
            vs.sort_unstable();
            let rank = ((q * vs.len() as f64).ceil() as usize).max(1);
            let exact = vs[rank - 1];
            let got = h.quantile_ns(q);
            prop_assert!(got >= exact);
            prop_assert!((got - exact) as f64 <= exact as f64 / 31.0 + 1.0);
        }
    }
}
