//! Service side. The daemon as a process: load the configuration, open the bus, build the actuators, start
//! the real-time thread, serve the control socket, handle signals (SIGTERM/SIGINT: safe stop; SIGHUP:
//! reload gains), tell systemd, draw the status line.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::thread;
use std::time::{Duration, Instant};

use nix::sys::signal::{SigSet, Signal};
use nix::sys::signalfd::{SfdFlags, SignalFd};

use crate::io::actuator::ActuatorIo;
use crate::io::can::Bus;
use crate::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use crate::io::can_actuators::{CanActuators, CanSetup, CanSetupError};
use crate::io::canopen::master::{DriveConfig, PdoSetup};
use crate::io::canopen::{BadNodeId, NodeId};
use crate::rt::channels::{Channels, StatusSnapshot};
use crate::rt::cycle::{ControlCycle, CycleError};
use crate::rt::histogram::Percentiles;
use crate::rt::os;
use crate::rt::probe::Probe;
use crate::rt::runner::{self, RunFor, RunReport};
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
    Actuators(#[from] CanSetupError),
    #[error(transparent)]
    Server(#[from] ServerError),
    #[error(transparent)]
    Ethercat(#[from] crate::service::ethercat::EthercatError),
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
            let io = can_actuators(bus, &settings, os::now_ns)?;
            run_with(io, settings, opts)
        }
        BusSettings::SocketCan { iface } => {
            let bus = SocketCanBus::open(iface, &SocketCanOptions::default())?;
            tracing::info!("bus: SocketCAN {iface}");
            let mut io = can_actuators(bus, &settings, os::now_ns)?;
            io.measure_from_kernel_timestamps(os::realtime_now_ns);
            run_with(io, settings, opts)
        }
        BusSettings::Ethercat(e) => {
            let io = crate::service::ethercat::ethercat_actuators(e, &settings, os::now_ns)?;
            run_with(io, settings, opts)
        }
    }
}

/// What the CANopen-over-CAN actuators need from the settings (drive node, timeouts, the rated torque to
/// check, the sensor frame).
pub fn can_setup(s: &Settings) -> Result<CanSetup, BadNodeId> {
    Ok(CanSetup {
        drive: DriveConfig {
            node: NodeId::new(s.drive.node_id)?,
            heartbeat_producer_ms: s.drive.heartbeat_producer_ms,
            heartbeat_timeout_ns: s.drive.heartbeat_timeout.as_nanos() as u64,
            sdo_timeout_ns: s.drive.sdo_timeout.as_nanos() as u64,
            transition_timeout_ns: s.drive.state_timeout.as_nanos() as u64,
            pdo_setup: PdoSetup::Configure,
            enable_on_start: false,
            expected_rated_torque_nm: Some(s.drive.rated_torque_nm),
        },
        sensor_layout: s.sensor.layout,
        sensor_scaling: s.sensor.params,
        collect_deadline: s.cycle.collect_deadline,
    })
}

/// CANopen over CAN on `bus`, as the settings describe it; `now` (ns, monotonic) bounds the collect phase.
pub fn can_actuators<B: Bus>(
    bus: B,
    settings: &Settings,
    now: fn() -> u64,
) -> Result<CanActuators<B>, CanSetupError> {
    CanActuators::new(bus, &can_setup(settings)?, now)
}

/// How long the loop runs, what it calls after warm-up, and the benchmark's extra measurements.
pub(crate) struct Plan {
    pub(crate) run_for: RunFor,
    pub(crate) on_warm: Box<dyn FnMut() + Send>,
    pub(crate) probe: Option<Arc<Probe>>,
}

/// Start the loop thread: real-time settings first, then the loop. Returns the join handle and what the
/// real-time setup could not get.
pub(crate) fn spawn_loop<A: ActuatorIo + Send + 'static>(
    mut cycle: ControlCycle<A>,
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

pub(crate) fn check_rt(refused: &[String], require_rt: bool) -> Result<(), AppError> {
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

fn run_with<A: ActuatorIo + Send + 'static>(
    io: A,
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
    let cycle = ControlCycle::new(io, &settings)?;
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
