//! Service side. `sead bench-loop`: the real loop on the in-process simulated SEA for a while, measured
//! (wake latency also counted cyclictest's way, compute with and without the simulator's share,
//! allocations after warm-up) for `scripts/rt-bench.sh` and docs/performance.md.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use crate::io::can::{Bus, BusError, CanFrame, Received};
use crate::os;
use crate::rt::channels::Channels;
use crate::rt::cycle::ControlCycle;
use crate::rt::histogram::Percentiles;
use crate::rt::probe::Probe;
use crate::rt::runner::RunFor;
use crate::service::app::{AppError, Plan, can_actuators, check_rt, spawn_loop};
use crate::service::config::{BusSettings, Settings};
use crate::service::simulated::sim_params_all;
use crate::sim::SimBus;
use crate::sim::faults::FaultsConfig;

#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub config: PathBuf,
    pub seconds: f64,
    pub priority: Option<i32>,
    /// Wake at whole multiples of the period plus this phase (µs); `None`: one period after start.
    pub phase_us: Option<u64>,
}

/// Wake latency in whole µs read off a cyclictest-style histogram (`runner::WakeUsHistogram`).
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct WholeUs {
    pub p50_us: u64,
    pub p99_us: u64,
    pub max_us: u64,
}

/// What `sead bench-loop` measured (after warm-up).
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchReport {
    pub cycles: u64,
    pub wake_latency_us: Percentiles,
    /// The same wake latencies counted as cyclictest counts its own (truncated µs, 1 µs buckets).
    pub wake_latency_cyclictest_style: WholeUs,
    /// Wake to command sent, the embedded simulator's drive, sensor board and plant step included.
    pub compute_us: Percentiles,
    /// `compute_us` without the time spent inside the simulator (`SimBus::send`): sead's own work.
    pub compute_without_sim_us: Percentiles,
    pub frame_to_command_us: Percentiles,
    pub overruns: u64,
    pub allocations: u64,
    pub minor_faults: u64,
    pub realtime: bool,
    pub priority: i32,
}

/// The simulated bus, with the time spent in its `send` (where the lockstep simulator steps) added up.
struct TimedBus<B> {
    inner: B,
    probe: Arc<Probe>,
}

impl<B: Bus> Bus for TimedBus<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let t0 = os::now_ns();
        let r = self.inner.send(frame);
        let spent = os::now_ns().saturating_sub(t0);
        // Single writer (the loop thread): a plain load and store, no read-modify-write.
        let acc = &self.probe.bus_send_ns;
        acc.store(acc.load(Relaxed) + spent, Relaxed);
        r
    }

    fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
        self.inner.try_recv()
    }

    fn wait(&mut self, timeout: Duration) -> Result<bool, BusError> {
        self.inner.wait(timeout)
    }
}

/// The real loop on the in-process simulated SEA for `seconds`; `allocations` reads the process's
/// allocation counter (the binary's counting allocator).
pub fn bench_loop(opts: &BenchOptions, allocations: fn() -> u64) -> Result<BenchReport, AppError> {
    let settings = Settings::load(&opts.config)?;
    let seed = match settings.bus {
        BusSettings::Sim { seed } => seed,
        BusSettings::SocketCan { .. } | BusSettings::Ethercat(_) => 1,
    };
    let scheduled = settings.simulator.faults.kinds();
    if !scheduled.is_empty() {
        // The benchmark's figures are the fault-free loop's; a schedule would measure its faults.
        tracing::warn!(
            "bench-loop: the [simulator] fault schedule ({}) is not injected: the benchmark runs fault-free",
            scheduled.join(", ")
        );
    }
    let probe = Arc::new(Probe {
        grid_phase_ns: opts.phase_us.map(|us| us * 1000),
        ..Probe::default()
    });
    let bus = TimedBus {
        inner: SimBus::with_nodes(&sim_params_all(&settings, seed, 0, FaultsConfig::default()))?,
        probe: probe.clone(),
    };
    let ch = Arc::new(Channels::new(settings.telemetry.queue_len));
    let cycle = ControlCycle::new(can_actuators(bus, &settings, os::now_ns)?, &settings)?;
    let priority = opts.priority.unwrap_or(settings.cycle.priority);
    let cycles = (opts.seconds.max(0.001) / settings.cycle.period.as_secs_f64()).round() as u64;
    let at_warm = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let ch_warm = ch.clone();
    let mark = at_warm.clone();
    let on_warm = Box::new(move || {
        // Measure the steady state only: start-up (drive configuration) is not the loop's budget.
        ch_warm.status.wake_latency.reset();
        ch_warm.status.compute.reset();
        ch_warm.status.frame_to_command.reset();
        ch_warm.status.overruns.store(0, Relaxed);
        mark.store(allocations(), Relaxed);
    });
    let (handle, refused) = spawn_loop(
        cycle,
        ch.clone(),
        &settings,
        priority,
        Plan {
            run_for: RunFor::Cycles(cycles),
            on_warm,
            probe: Some(probe.clone()),
        },
        false,
    )?;
    check_rt(&refused, false)?;
    let report = handle
        .join()
        .map_err(|_| AppError::LoopPanicked)?
        .unwrap_or_default();
    let allocated = allocations().saturating_sub(at_warm.load(Relaxed));
    let st = &ch.status;
    Ok(BenchReport {
        cycles,
        wake_latency_us: st.wake_latency.percentiles(),
        wake_latency_cyclictest_style: WholeUs {
            p50_us: probe.wake_us.percentile_us(0.50),
            p99_us: probe.wake_us.percentile_us(0.99),
            max_us: probe.wake_us.max_us(),
        },
        compute_us: st.compute.percentiles(),
        compute_without_sim_us: probe.own_compute.percentiles(),
        frame_to_command_us: st.frame_to_command.percentiles(),
        overruns: st.overruns.load(Relaxed),
        allocations: allocated,
        minor_faults: report.minor_faults,
        realtime: refused.is_empty(),
        priority,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_loop_reports_sead_alone_and_cyclictest_style_figures() {
        let r = bench_loop(
            &BenchOptions {
                config: PathBuf::from("config/sim.toml"),
                seconds: 0.2,
                priority: Some(1),
                phase_us: Some(500),
            },
            || 0,
        )
        .expect("bench-loop on the simulator");
        assert_eq!(r.cycles, 200);
        // Each cycle's own compute is its whole compute minus the simulator's share.
        let (own, all) = (r.compute_without_sim_us, r.compute_us);
        assert!(
            own.p50 <= all.p50 && own.p99 <= all.p99 && own.max <= all.max,
            "{own:?} {all:?}"
        );
        assert!(own.max > 0.0);
        // Truncated whole µs never exceed the finer histogram's upper bucket bounds.
        let (ct, fine) = (r.wake_latency_cyclictest_style, r.wake_latency_us);
        assert!(
            ct.p50_us as f64 <= fine.p50 && ct.p99_us as f64 <= fine.p99,
            "{ct:?} {fine:?}"
        );
        assert_eq!(ct.max_us, (fine.max * 1e3) as u64 / 1000);
    }
}
