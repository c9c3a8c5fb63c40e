//! The daemon as a process: load the configuration, open the bus, start the real-time thread, serve the
//! control socket, handle signals (SIGTERM/SIGINT: safe stop; SIGHUP: reload gains), tell systemd, draw the
//! status line. Also `bench-loop`: the same loop on the in-process simulator, measured.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::thread;
use std::time::{Duration, Instant};

use nix::sys::signal::{SigSet, Signal};
use nix::sys::signalfd::{SfdFlags, SignalFd};

use crate::io::can::Bus;
use crate::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use crate::rt::channels::{Channels, StatusSnapshot};
use crate::rt::cycle::{ControlCycle, CycleError};
use crate::rt::histogram::Percentiles;
use crate::rt::os;
use crate::rt::runner::{self, Probe, RunFor, RunReport};
use crate::service::config::{BusSettings, ConfigError, Settings};
use crate::service::notify::{self, Notifier};
use crate::service::server::{self, ServerError, Shared};
use crate::service::simulated::sim_params;
use crate::sim::SimBus;
use crate::sim::faults::FaultsConfig;

/// How often the main thread looks at signals, telemetry, the watchdog and the status line.
const TICK: Duration = Duration::from_millis(5);
const STATUS_LINE_EVERY: Duration = Duration::from_millis(200);

#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("bus: {0}")]
    Bus(#[from] crate::io::can::BusError),
    #[error("simulator: {0}")]
    Sim(#[from] crate::sim::SimError),
    #[error(transparent)]
    Cycle(#[from] CycleError),
    #[error(transparent)]
    Server(#[from] ServerError),
    #[error("--require-rt: {0}")]
    NotRealtime(String),
    #[error("cannot start the loop thread: {0}")]
    Thread(std::io::Error),
    #[error("the loop thread panicked")]
    LoopPanicked,
    #[error("signal handling: {0}")]
    Signal(nix::Error),
}

#[derive(Clone, Debug)]
pub struct Options {
    pub config: PathBuf,
    pub require_rt: bool,
}

/// Run the daemon until SIGTERM/SIGINT; returns after the safe stop.
pub fn run(opts: &Options) -> Result<(), AppError> {
    let settings = Settings::load(&opts.config)?;
    match &settings.bus {
        BusSettings::Sim { seed } => {
            let bus = SimBus::new(&sim_params(&settings, *seed, FaultsConfig::default()))?;
            tracing::info!("bus: embedded simulated SEA (seed {seed})");
            run_with(bus, settings, opts)
        }
        BusSettings::SocketCan { iface } => {
            let bus = SocketCanBus::open(iface, &SocketCanOptions::default())?;
            tracing::info!("bus: SocketCAN {iface}");
            run_with(bus, settings, opts)
        }
    }
}

/// How long the loop runs, what it calls after warm-up, and the benchmark's extra measurements.
struct Plan {
    run_for: RunFor,
    on_warm: Box<dyn FnMut() + Send>,
    probe: Option<Arc<Probe>>,
}

/// Start the loop thread: real-time settings first, then the loop. Returns the join handle and what the
/// real-time setup could not get.
fn spawn_loop<B: Bus + Send + 'static>(
    mut cycle: ControlCycle<B>,
    ch: Arc<Channels>,
    settings: &Settings,
    priority: i32,
    plan: Plan,
    require_rt: bool,
) -> Result<(thread::JoinHandle<Option<RunReport>>, Vec<String>), AppError> {
    let (tx, rx) = std::sync::mpsc::channel();
    let period = settings.cycle.period;
    let cpu = settings.cycle.cpu;
    let handle = thread::Builder::new()
        .name("sead-rt".into())
        .stack_size(os::LOOP_STACK_BYTES)
        .spawn(move || {
            let outcome = os::make_realtime(priority, cpu);
            let full = outcome.is_full();
            let _ = tx.send(
                outcome
                    .refused
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>(),
            );
            if require_rt && !full {
                return None;
            }
            ch.status.realtime.store(full, Relaxed);
            let Plan {
                run_for,
                mut on_warm,
                probe,
            } = plan;
            Some(runner::run_probed(
                &mut cycle,
                &ch,
                period,
                run_for,
                &mut *on_warm,
                probe.as_deref(),
            ))
        })
        .map_err(AppError::Thread)?;
    let refused = rx.recv().unwrap_or_default();
    Ok((handle, refused))
}

fn check_rt(refused: &[String], require_rt: bool) -> Result<(), AppError> {
    if refused.is_empty() {
        return Ok(());
    }
    if require_rt {
        return Err(AppError::NotRealtime(refused.join("; ")));
    }
    for r in refused {
        tracing::warn!("real-time: {r}");
    }
    tracing::warn!(
        "running WITHOUT real-time guarantees (fine for a simulator on a laptop, not for a person)"
    );
    Ok(())
}

fn run_with<B: Bus + Send + 'static>(
    bus: B,
    settings: Settings,
    opts: &Options,
) -> Result<(), AppError> {
    // Signals go to a signalfd read by this thread; every thread started from here inherits the mask.
    let mut mask = SigSet::empty();
    for s in [Signal::SIGINT, Signal::SIGTERM, Signal::SIGHUP] {
        mask.add(s);
    }
    mask.thread_block().map_err(AppError::Signal)?;
    let signals = SignalFd::with_flags(&mask, SfdFlags::SFD_NONBLOCK | SfdFlags::SFD_CLOEXEC)
        .map_err(AppError::Signal)?;

    let ch = Arc::new(Channels::new(settings.telemetry.queue_len));
    let mut cycle = ControlCycle::new(bus, &settings, os::now_ns)?;
    if matches!(settings.bus, BusSettings::SocketCan { .. }) {
        cycle.measure_from_kernel_timestamps(os::realtime_now_ns);
    }
    let listener = server::bind(&settings.socket.path, settings.socket.group.as_deref())?;
    let (handle, refused) = spawn_loop(
        cycle,
        ch.clone(),
        &settings,
        settings.cycle.priority,
        Plan {
            run_for: RunFor::UntilStopped,
            on_warm: Box::new(|| {}),
            probe: None,
        },
        opts.require_rt,
    )?;
    if let Err(e) = check_rt(&refused, opts.require_rt) {
        let _ = handle.join();
        let _ = std::fs::remove_file(&settings.socket.path);
        return Err(e);
    }
    let shared = Arc::new(Shared::new(
        ch.clone(),
        settings.limits,
        settings.controller,
        refused.is_empty(),
    ));
    {
        let shared = shared.clone();
        thread::Builder::new()
            .name("sead-socket".into())
            .spawn(move || server::serve(listener, shared))
            .map_err(AppError::Thread)?;
    }
    tracing::info!(
        "control socket {} (seactl status); period {} µs, priority {}",
        settings.socket.path.display(),
        settings.cycle.period.as_micros(),
        settings.cycle.priority
    );

    let line = settings.telemetry.status_line && std::io::stderr().is_terminal();
    let mut notifier = Notifier::default();
    let mut last_line = Instant::now();
    loop {
        shared.fan_out();
        let mut stop = false;
        while let Ok(Some(sig)) = signals.read_signal() {
            match Signal::try_from(sig.ssi_signo as i32) {
                Ok(Signal::SIGHUP) => reload_gains(&opts.config, &shared),
                Ok(s) => {
                    tracing::info!("{s}: stopping safely");
                    stop = true;
                }
                Err(_) => {}
            }
        }
        if stop || ch.status.finished.load(Relaxed) {
            break;
        }
        let st = &ch.status;
        notify::send(notifier.check(st.running.load(Relaxed), st.cycles.load(Relaxed)));
        if line && last_line.elapsed() >= STATUS_LINE_EVERY {
            last_line = Instant::now();
            eprint!(
                "\r\x1b[K{}",
                status_line(&st.snapshot(), &st.wake_latency.percentiles())
            );
        }
        thread::sleep(TICK);
    }
    notify::stopping();
    ch.stop.store(true, Relaxed);
    let report = handle.join().map_err(|_| AppError::LoopPanicked)?;
    shared.fan_out();
    if let Ok(rows) = shared.stop_recording() {
        tracing::info!("recording flushed ({rows} rows)");
    }
    let _ = std::fs::remove_file(&settings.socket.path);
    if line {
        eprintln!();
    }
    match report {
        Some(r) if r.stopped_safely => {
            tracing::info!(
                "stopped after {} cycles ({} minor page faults in the loop after warm-up): zero torque, drive disabled",
                r.cycles,
                r.minor_faults
            )
        }
        Some(r) => tracing::warn!(
            "stopped after {} cycles; the drive did not confirm the disable",
            r.cycles
        ),
        None => {}
    }
    Ok(())
}

fn reload_gains(path: &Path, shared: &Shared) {
    match Settings::load(path) {
        Ok(s) => match shared.replace_gains(s.controller) {
            Ok(()) => tracing::info!("SIGHUP: gains reloaded from {}", path.display()),
            Err(e) => {
                tracing::warn!("SIGHUP: the loop refused the new gains ({e}); keeping the old ones")
            }
        },
        Err(e) => tracing::warn!("SIGHUP: {}: {e}; keeping the old gains", path.display()),
    }
}

/// The one-line live status.
pub fn status_line(s: &StatusSnapshot, wake: &Percentiles) -> String {
    let state = match s.fault {
        Some(f) => format!("fault ({})", f.name()),
        None => s.state.to_string(),
    };
    format!(
        "sead {state} {} | cycles {} | F {:7.2} N  ref {:7.2} N  err {:6.2} N | u {:7.4} Nm | wake p99 {:.0} µs max {:.0} µs | overruns {}",
        s.mode.name(),
        s.cycles,
        s.force_n,
        s.reference_n,
        s.reference_n - s.force_n,
        s.command_nm,
        wake.p99,
        wake.max,
        s.overruns
    )
}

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
    fn send(&mut self, frame: &crate::io::can::CanFrame) -> Result<(), crate::io::can::BusError> {
        let t0 = os::now_ns();
        let r = self.inner.send(frame);
        let spent = os::now_ns().saturating_sub(t0);
        // Single writer (the loop thread): a plain load and store, no read-modify-write.
        let acc = &self.probe.bus_send_ns;
        acc.store(acc.load(Relaxed) + spent, Relaxed);
        r
    }

    fn try_recv(&mut self) -> Result<Option<crate::io::can::Received>, crate::io::can::BusError> {
        self.inner.try_recv()
    }

    fn wait(&mut self, timeout: Duration) -> Result<bool, crate::io::can::BusError> {
        self.inner.wait(timeout)
    }
}

/// The real loop on the in-process simulated SEA for `seconds`; `allocations` reads the process's
/// allocation counter (the binary's counting allocator).
pub fn bench_loop(opts: &BenchOptions, allocations: fn() -> u64) -> Result<BenchReport, AppError> {
    let settings = Settings::load(&opts.config)?;
    let seed = match settings.bus {
        BusSettings::Sim { seed } => seed,
        BusSettings::SocketCan { .. } => 1,
    };
    let probe = Arc::new(Probe {
        grid_phase_ns: opts.phase_us.map(|us| us * 1000),
        ..Probe::default()
    });
    let bus = TimedBus {
        inner: SimBus::new(&sim_params(&settings, seed, FaultsConfig::default()))?,
        probe: probe.clone(),
    };
    let ch = Arc::new(Channels::new(settings.telemetry.queue_len));
    let cycle = ControlCycle::new(bus, &settings, os::now_ns)?;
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
