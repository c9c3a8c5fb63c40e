//! 1 kHz path. The real-time thread's body: an absolute 1 ms grid on CLOCK_MONOTONIC, one `ControlCycle::step` per
//! period, wake latency and compute time into the histograms, telemetry pushed without blocking, overruns
//! counted and skipped, and a safe stop (zero torque, drive disabled) before returning.

use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use crate::io::actuator::ActuatorIo;
use crate::rt::channels::{Channels, LoopStatus};
use crate::rt::cycle::ControlCycle;
use crate::rt::os;
use crate::rt::probe::Probe;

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

/// Run the loop on the calling thread (which the caller has made real-time). `on_warm` is called once,
/// after warm-up, from the loop thread (the benchmark starts its allocation count there).
pub fn run<A: ActuatorIo>(
    cycle: &mut ControlCycle<A>,
    ch: &Channels,
    period: Duration,
    run_for: RunFor,
    on_warm: &mut dyn FnMut(),
) -> RunReport {
    run_probed(cycle, ch, period, run_for, on_warm, None)
}

/// `run`, also filling `probe` when given.
pub fn run_probed<A: ActuatorIo>(
    cycle: &mut ControlCycle<A>,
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
