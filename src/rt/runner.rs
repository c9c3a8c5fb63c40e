//! The real-time thread's body: an absolute 1 ms grid on CLOCK_MONOTONIC, one `ControlCycle::step` per
//! period, wake latency and compute time into the histograms, telemetry pushed without blocking, overruns
//! counted and skipped, and a safe stop (zero torque, drive disabled) before returning.

use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicU32, AtomicU64};
use std::time::Duration;

use crate::io::can::Bus;
use crate::rt::channels::{Channels, LoopStatus};
use crate::rt::cycle::ControlCycle;
use crate::rt::histogram::Histogram;
use crate::rt::os;

/// Cycles after which the loop counts as started (drive start-up done, every code path touched once):
/// page faults are counted from here.
pub const WARMUP_CYCLES: u64 = 1000;
/// Longest safe stop: cycles of zero torque while the drive is told to disable.
const STOP_CYCLES: u32 = 200;

/// How long to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunFor {
    /// Until `Channels::stop` is set.
    UntilStopped,
    /// A fixed number of cycles after warm-up (benchmarks, tests), then a safe stop.
    Cycles(u64),
}

/// What a run measured beyond the histograms.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunReport {
    pub cycles: u64,
    /// Minor page faults of the loop thread after warm-up.
    pub minor_faults: u64,
    /// Whether the stop ended with the drive no longer taking torque.
    pub stopped_safely: bool,
}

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
    fn reset(&self) {
        self.own_compute.reset();
        self.wake_us.reset();
    }
}

/// Run the loop on the calling thread (which the caller has made real-time). `on_warm` is called once,
/// after warm-up, from the loop thread (the benchmark starts its allocation count there).
pub fn run<B: Bus>(
    cycle: &mut ControlCycle<B>,
    ch: &Channels,
    period: Duration,
    run_for: RunFor,
    on_warm: &mut dyn FnMut(),
) -> RunReport {
    run_probed(cycle, ch, period, run_for, on_warm, None)
}

/// `run`, also filling `probe` when given.
pub fn run_probed<B: Bus>(
    cycle: &mut ControlCycle<B>,
    ch: &Channels,
    period: Duration,
    run_for: RunFor,
    on_warm: &mut dyn FnMut(),
    probe: Option<&Probe>,
) -> RunReport {
    let period_ns = period.as_nanos() as u64;
    let now = os::now_ns();
    let start = match probe.and_then(|p| p.grid_phase_ns) {
        Some(phase) => (now / period_ns + 2) * period_ns + phase % period_ns,
        None => now + period_ns,
    };
    let mut next = start;
    let mut k: u64 = 0;
    let mut faults_at_warm = None;
    let mut stopping: Option<u32> = None;
    let mut stopped_safely = false;
    loop {
        os::sleep_until_ns(next);
        let woke = os::now_ns();
        let late = woke.saturating_sub(next);
        let mut overrun = false;
        if late >= period_ns {
            // Skip the missed periods and stay on the grid.
            let missed = late / period_ns;
            next += missed * period_ns;
            k += missed;
            overrun = true;
            LoopStatus::bump(&ch.status.overruns, 1);
            LoopStatus::bump(&ch.status.missed_periods, missed);
        }
        ch.status.wake_latency.record(late);
        let bus_before = probe.map(|p| p.bus_send_ns.load(Relaxed));

        let mut sample = cycle.step(next - start, overrun, ch);

        let compute = os::now_ns().saturating_sub(woke);
        ch.status.compute.record(compute);
        if let (Some(p), Some(before)) = (probe, bus_before) {
            let in_bus = p.bus_send_ns.load(Relaxed).saturating_sub(before);
            p.own_compute.record(compute.saturating_sub(in_bus));
            p.wake_us.record(late);
        }
        sample.wake_latency_ns = late;
        sample.compute_ns = compute;
        if ch.telemetry.push(sample).is_err() {
            LoopStatus::bump(&ch.status.telemetry_dropped, 1);
        }
        ch.status.publish(&sample);
        if k == 0 {
            ch.status.running.store(true, Relaxed);
        }
        if k == WARMUP_CYCLES {
            faults_at_warm = Some(os::thread_minor_faults());
            if let Some(p) = probe {
                p.reset();
            }
            on_warm();
        }

        let done = match run_for {
            RunFor::UntilStopped => ch.stop.load(Relaxed),
            RunFor::Cycles(n) => k >= WARMUP_CYCLES + n,
        };
        match stopping {
            None if done => {
                cycle.request_stop();
                stopping = Some(STOP_CYCLES);
            }
            Some(left) => {
                if cycle.drive_idle() {
                    stopped_safely = true;
                    break;
                }
                if left == 0 {
                    break;
                }
                stopping = Some(left - 1);
            }
            None => {}
        }
        k += 1;
        next += period_ns;
    }
    let minor_faults = faults_at_warm.map_or(0, |f| os::thread_minor_faults().saturating_sub(f));
    ch.status.finished.store(true, Relaxed);
    RunReport {
        cycles: k + 1,
        minor_faults,
        stopped_safely,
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
