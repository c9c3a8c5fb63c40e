//! 1 kHz path. The real-time thread's body: an absolute 1 ms grid on CLOCK_MONOTONIC, one `ControlCycle::step` per
//! period, wake latency and compute time into the histograms, telemetry pushed without blocking, overruns
//! counted and skipped, and a safe stop (zero torque, drive disabled) before returning.
//!
//! A panic inside a cycle is caught here (`catch_unwind` around `ControlCycle::step`): the cycle's own state
//! is no longer trusted, so the stop that follows talks to its actuators directly (zero torque and power
//! off in the same period, then every period until the drive no longer takes torque or `STOP_CYCLES` pass),
//! publishes the `loop-panic` fault, and returns the panic in the report for the caller to log and exit on.

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use crate::io::actuator::{ActuatorIo, Axis, DriveCommand, MAX_AXES, Power};
use crate::io::cia402::Cia402State;
use crate::os;
use crate::rt::channels::{Channels, LoopStatus, Sample};
use crate::rt::cycle::ControlCycle;
use crate::rt::probe::Probe;
use crate::rt::supervisor::{Fault, State};

/// Cycles after which the loop counts as started (drive start-up done, every code path touched once):
/// page faults are counted from here.
pub const WARMUP_CYCLES: u64 = 1000;
/// Longest safe stop: cycles of zero torque while the drive is told to disable.
pub const STOP_CYCLES: u32 = 200;

/// How long to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunFor {
    /// Until `Channels::stop` is set.
    UntilStopped,
    /// A fixed number of cycles after warm-up (benchmarks, tests), then a safe stop.
    Cycles(u64),
}

/// What a run measured beyond the histograms.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunReport {
    pub cycles: u64,
    /// Minor page faults of the loop thread after warm-up.
    pub minor_faults: u64,
    /// Whether the stop ended with the drive no longer taking torque.
    pub stopped_safely: bool,
    /// A cycle panicked: what it said, and how the stop after it went.
    pub panic: Option<LoopPanic>,
}

/// A panic caught in a cycle and the stop that followed it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LoopPanic {
    /// The panic's message (its payload when that is a string).
    pub message: String,
    /// The loop cycle (`k`) that panicked.
    pub at_cycle: u64,
    /// Periods after the panicking one until the drive reported that it no longer takes torque (`None`:
    /// it did not within `STOP_CYCLES`, or the actuators panicked too).
    pub drive_off_after: Option<u32>,
    /// The actuators themselves panicked during the stop.
    pub io_panicked: bool,
}

fn panic_message(p: &(dyn Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(not a string)".into())
}

const STOP: DriveCommand = DriveCommand {
    power: Power::Off,
    torque_nm: 0.0,
};

fn io_idle<A: ActuatorIo>(io: &A) -> bool {
    (0..io.axes()).filter_map(Axis::new).all(|a| {
        let d = io.feedback(a).drive;
        !d.torque_enabled && d.state != Some(Cia402State::OperationEnabled)
    })
}

fn command_stop<A: ActuatorIo>(io: &mut A) {
    for a in (0..io.axes()).filter_map(Axis::new) {
        io.set_command(a, STOP);
    }
}

/// The stop after a panic: the cycle is not trusted, its actuators are. Zero torque and power off go out
/// in the panicking period itself, then once per period until every axis reports that it no longer takes
/// torque, at most `STOP_CYCLES` periods. Status shows the `loop-panic` fault all along.
fn stop_after_panic<A: ActuatorIo>(
    cycle: &mut ControlCycle<A>,
    ch: &Channels,
    grid: (u64, u64, u64),
    last: &[Option<Sample>; MAX_AXES],
) -> (Option<u32>, bool) {
    let (start, mut next, period_ns) = grid;
    let io = cycle.io_mut();
    let publish = |n: u32, t_ns: u64| {
        for mut s in last.iter().flatten().copied() {
            s.cycle += u64::from(n) + 1;
            s.t_s = t_ns.saturating_sub(start) as f64 * 1e-9;
            s.cmd_nm = 0.0;
            s.state = State::Fault {
                cause: Fault::LoopPanic,
                drive_off: true,
            };
            if ch.telemetry.push(s).is_err() {
                LoopStatus::bump(&ch.status.telemetry_dropped, 1);
            }
            ch.status.publish(&s);
        }
    };
    // This period: whatever the cycle got to, zero torque and power off now.
    let now = catch_unwind(AssertUnwindSafe(|| {
        command_stop(io);
        io.end_cycle(next - start);
    }));
    if now.is_err() {
        publish(0, next);
        return (None, true);
    }
    publish(0, next);
    for n in 1..=STOP_CYCLES {
        next += period_ns;
        os::sleep_until_ns(next);
        let t = next - start;
        let step = catch_unwind(AssertUnwindSafe(|| {
            io.begin_cycle(t);
            let idle = io_idle(io);
            command_stop(io);
            io.end_cycle(t);
            idle
        }));
        publish(n, next);
        match step {
            Ok(true) => return (Some(n), false),
            Ok(false) => {}
            Err(_) => return (None, true),
        }
    }
    (None, false)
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
    ch.frames.set_origin_ns(start);
    let mut k: u64 = 0;
    let mut faults_at_warm = None;
    let mut stopping: Option<u32> = None;
    let mut stopped_safely = false;
    let mut last: [Option<Sample>; MAX_AXES] = [None; MAX_AXES];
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

        let stepped = catch_unwind(AssertUnwindSafe(|| cycle.step(next - start, overrun, ch)));
        match stepped {
            Ok(_) => {}
            Err(payload) => {
                let (drive_off_after, io_panicked) =
                    stop_after_panic(cycle, ch, (start, next, period_ns), &last);
                ch.status.finished.store(true, Relaxed);
                return RunReport {
                    cycles: k + 1,
                    minor_faults: 0,
                    stopped_safely: drive_off_after.is_some(),
                    panic: Some(LoopPanic {
                        message: panic_message(&*payload),
                        at_cycle: k,
                        drive_off_after,
                        io_panicked,
                    }),
                };
            }
        };

        let compute = os::now_ns().saturating_sub(woke);
        ch.status.compute.record(compute);
        if let (Some(p), Some(before)) = (probe, bus_before) {
            let in_bus = p.bus_send_ns.load(Relaxed).saturating_sub(before);
            p.own_compute.record(compute.saturating_sub(in_bus));
            p.wake_us.record(late);
        }
        for (i, s) in cycle.samples().iter().enumerate() {
            let mut sample = *s;
            sample.wake_latency_ns = late;
            sample.compute_ns = compute;
            if ch.telemetry.push(sample).is_err() {
                LoopStatus::bump(&ch.status.telemetry_dropped, 1);
            }
            ch.status.publish(&sample);
            last[i] = Some(sample);
        }
        if k == 0 {
            ch.status.running.store(true, Relaxed);
        }
        // `>=`, once: an overrun that skips periods may jump over the warm-up cycle itself (the benchmark's
        // allocation and page-fault marks would then never be taken).
        if k >= WARMUP_CYCLES && faults_at_warm.is_none() {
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
        panic: None,
    }
}
