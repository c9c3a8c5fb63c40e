//! Service side. The daemon as a process: load the configuration, open the bus, build the actuators, start
//! the real-time thread, serve the control socket, handle signals (SIGTERM/SIGINT: safe stop; SIGHUP:
//! reload gains), tell systemd, draw the status line.
//!
//! Failing safe: one instance per socket (`service::instance`, taken before the socket or the bus); a panic
//! in a cycle is caught by the runner, which stops the drive on the same actuators, and ends the process
//! with an error; a panic on any other thread (the panic hook installed here) asks the loop for its safe
//! stop and waits for it before the thread unwinds, and the process then ends with an error too. systemd's
//! watchdog is fed by its own thread (`sead-watchdog`), which does nothing but read the loop's cycle
//! counter and notify: no disk IO, no lock shared with the socket or the recorder.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use nix::sys::signal::{SigSet, Signal};
use nix::sys::signalfd::{SfdFlags, SignalFd};

use crate::io::actuator::ActuatorIo;
use crate::io::can::Bus;
use crate::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use crate::io::can_actuators::{CanActuators, CanAxisSetup, CanSetup, CanSetupError};
use crate::io::canopen::master::{DriveConfig, OnMasterLoss, PdoSetup, Supervision};
use crate::io::canopen::{BadNodeId, NodeId};
use crate::os;
use crate::rt::channels::{Channels, StatusSnapshot};
use crate::rt::cycle::{ControlCycle, CycleError};
use crate::rt::histogram::Percentiles;
use crate::rt::probe::Probe;
use crate::rt::runner::{self, RunFor, RunReport};
use crate::service::config::{AxisSettings, BusSettings, ConfigError, MasterLoss, Settings};
use crate::service::identity::{self, EnableOnStartRefused};
use crate::service::instance::{self, InstanceError, InstanceLock};
use crate::service::notify::{self, Notifier};
use crate::service::protocol::AxisTarget;
use crate::service::server::{self, ServerError, Shared};
use crate::service::simulated::sim_params_all;
use crate::sim::SimBus;
use crate::sim::faults::FaultsConfig;

/// How often the main thread looks at signals, telemetry and the status line.
const TICK: Duration = Duration::from_millis(5);
/// How often the watchdog thread looks at the loop's cycle counter (well under any WatchdogSec/2).
const WATCHDOG_TICK: Duration = Duration::from_millis(20);
/// How long a panicking non-loop thread waits for the loop's safe stop before it unwinds.
const PANIC_STOP_WAIT: Duration = Duration::from_secs(2);
/// The loop thread's name (the panic hook tells it from the others by it).
pub const RT_THREAD: &str = "sead-rt";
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
    /// The cyclic frames of the axes on a CAN bus do not fit in a period (`config::budget`).
    #[error(
        "bus {bus}: the cyclic frames do not fit in a period at worst-case bit stuffing: {verdict} (`sead --check` prints the arithmetic)"
    )]
    BusBudget { bus: String, verdict: String },
    #[error("--require-rt: {0}")]
    NotRealtime(String),
    #[error("cannot start the loop thread: {0}")]
    Thread(std::io::Error),
    #[error("the loop thread panicked")]
    LoopPanicked,
    #[error("the control loop panicked at cycle {at_cycle}{location}: {message}; {stop}")]
    CyclePanicked {
        message: String,
        location: String,
        at_cycle: u64,
        stop: String,
    },
    #[error("a thread of sead panicked ({0}); the loop was stopped safely first")]
    ThreadPanicked(String),
    #[error(transparent)]
    Instance(#[from] InstanceError),
    #[error(transparent)]
    EnableOnStart(#[from] EnableOnStartRefused),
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
    // Before the lock, the bus or the socket: nothing is opened, nothing energized.
    refuse_over_budget(&settings)?;
    for a in settings.advisories() {
        tracing::warn!("{a}");
    }
    // Before the bus or the socket: a second sead on this configuration stops here.
    let lock = instance::acquire(&settings.socket.path)?;
    match &settings.bus {
        BusSettings::Sim { seed } => {
            let sim = settings.simulator;
            let buses = sim_buses(&settings, *seed, sim.faults_axis, sim.faults)?;
            tracing::info!(
                "bus: embedded simulated SEA, {} axes on {} buses (seed {seed})",
                settings.axes.len(),
                buses.len()
            );
            let io = can_actuators_on(buses, &settings, os::now_ns)?;
            run_with(io, settings, opts, lock)
        }
        BusSettings::SocketCan { .. } => {
            // Its own SYNC comes back (CAN_RAW_RECV_OWN_MSGS): frames received before it are not this cycle's.
            let options = SocketCanOptions {
                receive_own: true,
                ..SocketCanOptions::default()
            };
            let mut buses = Vec::with_capacity(settings.buses.len());
            for (b, line) in settings.buses.iter().enumerate() {
                let BusSettings::SocketCan { iface } = &line.transport else {
                    unreachable!("config: every [[bus]] is of the first's kind")
                };
                let mut bus = SocketCanBus::open(iface, &options)?;
                tracing::info!(
                    "bus {}: SocketCAN {iface}, {} axes",
                    line.name,
                    settings.axes_on(b).count()
                );
                if settings.cycle.enable_on_start {
                    check_drive_may_enable_on_start(&mut bus, &settings, b)?;
                }
                buses.push(bus);
            }
            let mut io = can_actuators_on(buses, &settings, os::now_ns)?;
            io.measure_from_kernel_timestamps(os::realtime_now_ns);
            io.expect_sync_echo();
            run_with(io, settings, opts, lock)
        }
        BusSettings::Ethercat(e) => {
            let io = crate::service::ethercat::ethercat_actuators(e, &settings, os::now_ns)?;
            run_with(io, settings, opts, lock)
        }
    }
}

/// A CAN bus whose cyclic frames do not fit in a period (the arithmetic of `sead --check`) is refused before
/// anything is opened: an overloaded bus would show only as late frames and faults with a person attached.
pub fn refuse_over_budget(settings: &Settings) -> Result<(), AppError> {
    let budgets = crate::service::config::budget::can_budgets(settings);
    match budgets.into_iter().find(|b| !b.fits) {
        Some(b) => {
            for l in &b.lines {
                tracing::error!("bus budget: {l}");
            }
            Err(AppError::BusBudget {
                verdict: b.verdict().to_string(),
                bus: b.bus,
            })
        }
        None => Ok(()),
    }
}

/// `enable_on_start` on bus `bus_index`: only for the project's simulated drives (identity 0x1018 of every
/// drive on it), refused otherwise.
pub fn check_drive_may_enable_on_start<B: Bus>(
    bus: &mut B,
    settings: &Settings,
    bus_index: usize,
) -> Result<(), AppError> {
    for a in settings.axes_on(bus_index).map(|i| &settings.axes[i]) {
        let node = NodeId::new(a.drive.node_id).map_err(CanSetupError::from)?;
        let read = identity::read_identity(bus, node, a.drive.sdo_timeout, os::now_ns);
        if let Ok(id) = &read {
            tracing::info!("axis {}: drive identity 0x1018: {id}", a.name);
        }
        identity::check_enable_on_start(node, read)?;
    }
    tracing::info!("enable_on_start: every drive is the project's simulator");
    Ok(())
}

/// What the CANopen-over-CAN actuators need from the settings: every axis' drive (node, timeouts, the
/// rated torque to check) and sensor frame, and the collect deadline.
pub fn can_setup(s: &Settings) -> Result<CanSetup, BadNodeId> {
    Ok(CanSetup {
        axes: s
            .axes
            .iter()
            .map(can_axis_setup)
            .collect::<Result<_, _>>()?,
        collect_deadlines: s.buses.iter().map(|b| b.collect_deadline).collect(),
    })
}

fn can_axis_setup(a: &AxisSettings) -> Result<CanAxisSetup, BadNodeId> {
    let d = &a.drive;
    Ok(CanAxisSetup {
        bus: a.bus,
        drive: DriveConfig {
            node: NodeId::new(d.node_id)?,
            heartbeat_producer_ms: d.heartbeat_producer_ms,
            heartbeat_timeout_ns: d.heartbeat_timeout.as_nanos() as u64,
            sdo_timeout_ns: d.sdo_timeout.as_nanos() as u64,
            transition_timeout_ns: d.state_timeout.as_nanos() as u64,
            pdo_setup: PdoSetup::Configure,
            enable_on_start: false,
            expected_rated_torque_nm: Some(d.rated_torque_nm),
            supervision: Some(Supervision {
                master_node: NodeId::new(d.master_node_id)?,
                heartbeat_period_ns: d.master_heartbeat.as_nanos() as u64,
                consumer_timeout_ms: d.master_timeout_ms,
                on_loss: match d.on_master_loss {
                    MasterLoss::QuickStop => OnMasterLoss::QuickStop,
                    MasterLoss::DisableVoltage => OnMasterLoss::DisableVoltage,
                },
                torque_slope_permille_per_s: d.torque_slope_permille_per_s(),
                max_torque_permille: d.limit_permille,
                max_current_permille: d.limit_permille,
            }),
            tpdo_missing_cycles: d.tpdo_missing_cycles,
        },
        sensor_layout: a.sensor.layout,
        sensor_scaling: a.sensor.params,
    })
}

/// CANopen over CAN on `bus`, every configured axis, as the settings describe them; `now` (ns, monotonic)
/// bounds the collect phase. A configuration of several buses needs `can_actuators_on`.
pub fn can_actuators<B: Bus>(
    bus: B,
    settings: &Settings,
    now: fn() -> u64,
) -> Result<CanActuators<B>, CanSetupError> {
    can_actuators_on(vec![bus], settings, now)
}

/// CANopen over CAN on `buses`, one per `Settings::buses` in that order, every configured axis on its bus.
pub fn can_actuators_on<B: Bus>(
    buses: Vec<B>,
    settings: &Settings,
    now: fn() -> u64,
) -> Result<CanActuators<B>, CanSetupError> {
    CanActuators::on_buses(buses, &can_setup(settings)?, now)
}

/// The embedded simulator: one `SimBus` per configured bus, each with the simulated drives and boards of
/// the axes on it (`sim_params_all`: `faults` on axis `faulty`).
pub fn sim_buses(
    settings: &Settings,
    seed: u64,
    faulty: usize,
    faults: FaultsConfig,
) -> Result<Vec<SimBus>, crate::sim::SimError> {
    let params = sim_params_all(settings, seed, faulty, faults);
    (0..settings.buses.len())
        .map(|b| {
            let on: Vec<_> = settings.axes_on(b).map(|i| params[i]).collect();
            SimBus::with_nodes(&on)
        })
        .collect()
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
        .name(RT_THREAD.into())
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

/// Run the daemon on `io` (built from `settings`) until SIGTERM/SIGINT or a failure; `lock` is this
/// configuration's instance lock, held until the return. Returns after the safe stop; an error when a
/// thread panicked (the loop stopped the drive first) or the start failed.
pub fn run_with<A: ActuatorIo + Send + 'static>(
    mut io: A,
    settings: Settings,
    opts: &Options,
    lock: InstanceLock,
) -> Result<(), AppError> {
    let _lock = lock;
    // Signals go to a signalfd read by this thread; every thread started from here inherits the mask.
    let mut mask = SigSet::empty();
    for s in [Signal::SIGINT, Signal::SIGTERM, Signal::SIGHUP] {
        mask.add(s);
    }
    mask.thread_block().map_err(AppError::Signal)?;
    let signals = SignalFd::with_flags(&mask, SfdFlags::SFD_NONBLOCK | SfdFlags::SFD_CLOEXEC)
        .map_err(AppError::Signal)?;

    let ch = Arc::new(Channels::new(settings.telemetry.queue_len));
    io.tap_frames(ch.frames.clone());
    let cycle = ControlCycle::new(io, &settings)?;
    let listener = server::bind(&settings.socket.path, settings.socket.group.as_deref())?;
    let elsewhere = install_panic_hook(ch.clone());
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
    let shared = Arc::new(Shared::for_axes(
        ch.clone(),
        settings
            .axes
            .iter()
            .map(|a| AxisTarget {
                name: a.name.clone(),
                limits: a.limits,
            })
            .collect(),
        settings.socket.clone(),
        refused.is_empty(),
    ));
    // MCAP recordings carry the configuration text and its hash.
    match crate::service::mcap_messages::ConfigSource::read(&opts.config) {
        Ok(c) => shared.set_config(c),
        Err(e) => tracing::warn!(
            "{}: {e}; recordings will not carry it",
            opts.config.display()
        ),
    }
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

    let watchdog = spawn_watchdog(ch.clone())?;
    let line = settings.telemetry.status_line && std::io::stderr().is_terminal();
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
        if stop || ch.status.finished.load(Relaxed) || elsewhere.panicked.load(Relaxed) {
            break;
        }
        let st = &ch.status;
        if line && last_line.elapsed() >= STATUS_LINE_EVERY {
            last_line = Instant::now();
            eprint!(
                "\r\x1b[K{}",
                status_line(&st.snapshot(), &st.wake_latency.percentiles())
            );
        }
        thread::sleep(TICK);
    }
    // The safe stop first: telling systemd can block (a notify socket nobody reads).
    ch.stop.store(true, Relaxed);
    notify::stopping();
    let report = handle.join().map_err(|_| {
        // Outside a cycle (the runner's own code): nothing stopped the drive but its own supervision.
        let at = lock_ignoring_poison(&RT_PANIC_LOCATION).take();
        tracing::error!(
            "the loop thread died of a panic outside a cycle (at {}): sead could not stop the drive",
            at.as_deref().unwrap_or("an unknown place")
        );
        AppError::LoopPanicked
    })?;
    let _ = watchdog.join();
    shared.fan_out();
    shared.finish_journal();
    match shared.stop_recording() {
        Ok(rows) => tracing::info!("recording flushed ({rows} rows)"),
        Err(e) if e == "not recording" => {}
        Err(e) => tracing::error!("{e}"),
    }
    let _ = std::fs::remove_file(&settings.socket.path);
    if line {
        eprintln!();
    }
    if let Some(p) = report.as_ref().and_then(|r| r.panic.clone()) {
        let stop = match (p.drive_off_after, p.io_panicked) {
            (Some(n), _) => format!(
                "zero torque and power off sent in the same period, the drive reported it takes no torque {n} periods later"
            ),
            (None, true) => "the actuators panicked too during the stop: the drive's own supervision has to stop it".into(),
            (None, false) => format!(
                "zero torque and power off sent, but the drive did not confirm within {} periods",
                runner::STOP_CYCLES
            ),
        };
        let location = lock_ignoring_poison(&RT_PANIC_LOCATION)
            .take()
            .map(|l| format!(" ({l})"))
            .unwrap_or_default();
        let e = AppError::CyclePanicked {
            message: p.message,
            location,
            at_cycle: p.at_cycle,
            stop,
        };
        tracing::error!("{e}");
        return Err(e);
    }
    if let Some(what) = lock_ignoring_poison(&elsewhere.what).take() {
        log_stop(report.as_ref());
        return Err(AppError::ThreadPanicked(what));
    }
    log_stop(report.as_ref());
    Ok(())
}

fn log_stop(report: Option<&RunReport>) {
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
}

fn lock_ignoring_poison<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Where the loop thread's last panic happened (its hook records it; the report comes after the stop).
static RT_PANIC_LOCATION: Mutex<Option<String>> = Mutex::new(None);

/// What the panic hook saw on threads other than the loop's.
#[derive(Default)]
struct PanicElsewhere {
    panicked: AtomicBool,
    what: Mutex<Option<String>>,
}

/// A panic on the loop thread is caught by the runner (which stops the drive itself): here it is only
/// located, and printed after the stop, so that nothing (stderr, the journal) delays the zero torque. A panic
/// on any other thread asks the loop for its safe stop and waits for it before the thread unwinds (when
/// the main thread unwinds the process ends, and the loop with it).
fn install_panic_hook(ch: Arc<Channels>) -> Arc<PanicElsewhere> {
    let seen = Arc::new(PanicElsewhere::default());
    let mine = seen.clone();
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let current = thread::current();
        if current.name() == Some(RT_THREAD) {
            *lock_ignoring_poison(&RT_PANIC_LOCATION) = info.location().map(ToString::to_string);
            return;
        }
        // Stop first: printing the panic (a backtrace, the journal) can take long.
        ch.stop.store(true, Relaxed);
        mine.panicked.store(true, Relaxed);
        let name = current.name().unwrap_or("unnamed").to_string();
        let at = info
            .location()
            .map(|l| format!(" at {l}"))
            .unwrap_or_default();
        lock_ignoring_poison(&mine.what).get_or_insert(format!("thread {name}{at}"));
        previous(info);
        let t = Instant::now();
        while !ch.status.finished.load(Relaxed) && t.elapsed() < PANIC_STOP_WAIT {
            thread::sleep(Duration::from_millis(1));
        }
    }));
    seen
}

/// systemd's watchdog, fed from a thread that does nothing else: READY=1 once the loop runs, WATCHDOG=1
/// only while its cycle counter advances. Ends with the loop.
fn spawn_watchdog(ch: Arc<Channels>) -> Result<thread::JoinHandle<()>, AppError> {
    thread::Builder::new()
        .name("sead-watchdog".into())
        .spawn(move || {
            let mut notifier = Notifier::default();
            while !ch.status.finished.load(Relaxed) && !ch.stop.load(Relaxed) {
                let st = &ch.status;
                notify::send(notifier.check(st.running.load(Relaxed), st.cycles.load(Relaxed)));
                thread::sleep(WATCHDOG_TICK);
            }
        })
        .map_err(AppError::Thread)
}

fn reload_gains(path: &Path, shared: &Shared) {
    let s = match Settings::load(path) {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!("SIGHUP: {}: {e}; keeping the old gains", path.display());
            return;
        }
    };
    // Every axis its own gains (a file that changed its axes applies to those that are still there).
    for (i, a) in s.axes.iter().enumerate() {
        let Some(axis) = crate::io::actuator::Axis::new(i) else {
            continue;
        };
        match shared.replace_gains_of(axis, a.controller) {
            Ok(()) => tracing::info!(
                "SIGHUP: axis {}: gains reloaded from {}",
                a.name,
                path.display()
            ),
            Err(e) => tracing::warn!(
                "SIGHUP: axis {}: the loop refused the new gains ({e}); keeping the old ones",
                a.name
            ),
        }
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
