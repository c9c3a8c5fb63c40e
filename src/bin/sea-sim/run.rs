//! `sea-sim run`: the simulated drive and sensor board (`sead::sim::SimNode`) on a SocketCAN interface.
//! Thin: arguments and config in, then a loop that feeds received frames and the monotonic clock to the
//! node and sends what it produces. The loop wakes at least once a period whether or not frames arrive, so
//! the node's clock (heartbeat producer, consumer heartbeat of the master, its reaction) goes on when the
//! master and its SYNCs are gone. Logs to stderr; SIGINT / SIGTERM end it.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, bail};
use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};
use sead::io::can::candump::{MAX_LINE, write_line};
use sead::io::can::error_frame;
use sead::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use sead::io::can::{Bus, BusError, BusEvent, CanErrorKind};
use sead::sim::config::SimConfig;
use sead::sim::consumer::ConsumerState;
use sead::sim::{SimNode, SimOutput, SimParams, Timing};
use socketcan::{CanErrorFrame, CanSocket, Socket};

#[derive(clap::Args)]
pub struct Args {
    /// CAN interface to put the simulated devices on.
    #[arg(long, default_value = "vcan0")]
    iface: String,
    /// TOML file (see tests/data/sea-sim.toml; several axes: `[[axis]]` tables at the daemon's addresses, as
    /// config/sea-sim-exo-vcan.toml); flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Each SYNC advances the plant one period (the default).
    #[arg(long, conflicts_with = "free_run")]
    lockstep: bool,
    /// The plant runs on its own 1 kHz clock; SYNC only samples it.
    #[arg(long)]
    free_run: bool,
    /// CANopen node id of the drive (default 1).
    #[arg(long)]
    node_id: Option<u8>,
    /// Seed of the sensor noise and the noise bursts.
    #[arg(long)]
    seed: Option<u64>,
    /// CAN id of the sensor board's frame (default 0x120; sead's `sensor.frame_id`), decimal or 0x-hex.
    #[arg(long, value_parser = parse_can_id)]
    sensor_frame_id: Option<u32>,
    /// Write all traffic, both directions, as a candump log.
    #[arg(long)]
    candump: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Simulated axes, each its own drive, sensor board and plant (1..=8): axis k (1 = the first) at node
    /// id `node_id + k − 1`, sensor frame `sensor_frame_id + k − 1`, seed `seed + k − 1` (as sead's
    /// `[[axis]]` tables of config/exo-vcan.toml; or the config file's own `[[axis]]` tables). A fault flag starting with `axis = k,` acts on axis k
    /// only (default the first), e.g. --drop-sensor 'axis = 2, from_s = 3.0, to_s = 3.5'.
    #[arg(long, default_value_t = 1)]
    axes: usize,
    #[command(flatten)]
    faults: Box<FaultFlags>,
}

/// Faults, each the fields of its `[faults]` entry in the config file.
#[derive(clap::Args)]
struct FaultFlags {
    /// Fault: drop sensor frames, e.g. 'from_s = 2.0, to_s = 2.1, every = 3' (any fault: a leading
    /// 'axis = k,' picks the axis of --axes).
    #[arg(long, value_name = "FIELDS")]
    drop_sensor: Option<String>,
    /// Fault: delay sensor frames, e.g. 'from_s = 3.0, to_s = 3.1, delay_s = 0.003'.
    #[arg(long, value_name = "FIELDS")]
    delay_sensor: Option<String>,
    /// Fault: freeze a sensor channel, e.g. 'from_s = 4.0, channel = "spring"'.
    #[arg(long, value_name = "FIELDS")]
    freeze_sensor: Option<String>,
    /// Fault: noise burst, e.g. 'from_s = 5.0, to_s = 5.2, channel = "spring", amplitude = 200'.
    #[arg(long, value_name = "FIELDS")]
    noise_burst: Option<String>,
    /// Fault: drive fault with EMCY, e.g. 'at_s = 6.0, code = 0x2310'.
    #[arg(long, value_name = "FIELDS")]
    drive_fault: Option<String>,
    /// Fault: stop the heartbeat, e.g. 'from_s = 8.0'.
    #[arg(long, value_name = "FIELDS")]
    heartbeat_loss: Option<String>,
    /// Fault: error frames, e.g. 'at_s = 7.0, count = 5, kind = "error-passive"'.
    #[arg(long, value_name = "FIELDS")]
    error_frames: Option<String>,
    /// Fault: the drive power-cycles (boot-up, defaults), e.g. 'at_s = 10.0, down_s = 0.05'.
    #[arg(long, value_name = "FIELDS")]
    drive_reboot: Option<String>,
    /// Fault: the drive's quick-stop input, e.g. 'from_s = 11.0, to_s = 11.2'.
    #[arg(long, value_name = "FIELDS")]
    quick_stop: Option<String>,
    /// Fault: safe torque off, e.g. 'from_s = 12.0, to_s = 12.5'.
    #[arg(long, value_name = "FIELDS")]
    sto: Option<String>,
    /// Fault: the sensor board power-cycles (encoder and counter from 0), e.g. 'at_s = 13.0'.
    #[arg(long, value_name = "FIELDS")]
    sensor_reboot: Option<String>,
    /// Fault: the drive stops sending TPDO1, e.g. 'from_s = 14.0, to_s = 14.1'.
    #[arg(long, value_name = "FIELDS")]
    tpdo_stop: Option<String>,
    /// Fault: the drive goes bus-off (silent, 0x6007 reaction), e.g. 'from_s = 15.0, to_s = 15.2'.
    #[arg(long, value_name = "FIELDS")]
    bus_off: Option<String>,
}

static STOP: AtomicBool = AtomicBool::new(false);

/// Receive buffer asked of the kernel (capped by net.core.rmem_max): a stalled simulator must not drop the
/// SYNCs and RPDOs a 1 kHz master keeps sending meanwhile (several seconds of them at ~1 kB per frame).
const RX_BUFFER_BYTES: usize = 4 << 20;

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

fn install_signal_handlers() -> anyhow::Result<()> {
    let action = SigAction::new(
        SigHandler::Handler(on_signal),
        SaFlags::empty(),
        SigSet::empty(),
    );
    for sig in [Signal::SIGINT, Signal::SIGTERM] {
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
        unsafe { sigaction(sig, &action) }.with_context(|| format!("installing {sig} handler"))?;
    }
    Ok(())
}

/// Most simulated axes (`sead::io::actuator::MAX_AXES`).
const MAX_AXES: usize = sead::io::actuator::MAX_AXES;

/// A fault flag's fields without its leading `axis = k,` and the axis it picks (0-based; the first by
/// default).
pub(crate) fn axis_of(fields: &str, axes: usize) -> anyhow::Result<(usize, String)> {
    let Some((first, rest)) = fields.split_once(',') else {
        return Ok((0, fields.to_string()));
    };
    let Some(("axis", k)) = first.split_once('=').map(|(a, b)| (a.trim(), b.trim())) else {
        return Ok((0, fields.to_string()));
    };
    match k.parse::<usize>() {
        Ok(k) if (1..=axes).contains(&k) => Ok((k - 1, rest.trim().to_string())),
        _ => bail!("axis = {k}: must be 1 to {axes} (--axes)"),
    }
}

/// One simulator per axis: `--axes N` from the flags' address, or the config file's `[[axis]]` tables.
fn params(args: &Args) -> anyhow::Result<Vec<SimParams>> {
    if !(1..=MAX_AXES).contains(&args.axes) {
        bail!("--axes {}: must be 1 to {MAX_AXES}", args.axes);
    }
    let (cfg, name) = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let cfg =
                SimConfig::parse(&text).with_context(|| format!("parsing {}", path.display()))?;
            (cfg, path.display().to_string())
        }
        None => (SimConfig::default(), String::new()),
    };
    let listed = !cfg.axis.is_empty();
    let file_axes = cfg.axis_params().with_context(|| name.clone())?;
    if listed {
        if args.axes != 1 && args.axes != file_axes.len() {
            bail!(
                "--axes {}: {name} lists {} [[axis]] tables (leave --axes out)",
                args.axes,
                file_axes.len()
            );
        }
        if args.node_id.is_some() || args.sensor_frame_id.is_some() {
            bail!(
                "--node-id / --sensor-frame-id: {name}'s [[axis]] tables give every axis' address"
            );
        }
    }
    let n = if listed { file_axes.len() } else { args.axes };
    // Without [[axis]] the file's faults are the first axis'; the others start clean.
    let mut faults: Vec<_> = if listed {
        file_axes.iter().map(|p| p.faults).collect()
    } else {
        let mut f = vec![cfg.faults; n];
        for x in f.iter_mut().skip(1) {
            *x = Default::default();
        }
        f
    };
    let f = &args.faults;
    for (kind, fields) in [
        ("drop_sensor", &f.drop_sensor),
        ("delay_sensor", &f.delay_sensor),
        ("freeze_sensor", &f.freeze_sensor),
        ("noise_burst", &f.noise_burst),
        ("drive_fault", &f.drive_fault),
        ("heartbeat_loss", &f.heartbeat_loss),
        ("error_frames", &f.error_frames),
        ("drive_reboot", &f.drive_reboot),
        ("quick_stop", &f.quick_stop),
        ("sto", &f.sto),
        ("sensor_reboot", &f.sensor_reboot),
        ("tpdo_stop", &f.tpdo_stop),
        ("bus_off", &f.bus_off),
    ] {
        if let Some(fields) = fields {
            let flag = || format!("--{}", kind.replace('_', "-"));
            let (axis, fields) = axis_of(fields, n).with_context(flag)?;
            faults[axis] = faults[axis].with_flag(kind, &fields).with_context(flag)?;
        }
    }
    let timing = if args.lockstep {
        Some(Timing::Lockstep)
    } else if args.free_run {
        Some(Timing::FreeRun)
    } else {
        None
    };
    if listed {
        return Ok(file_axes
            .into_iter()
            .zip(faults)
            .enumerate()
            .map(|(k, (p, faults))| SimParams {
                timing: timing.unwrap_or(p.timing),
                seed: args.seed.map_or(p.seed, |s| s.wrapping_add(k as u64)),
                faults,
                ..p
            })
            .collect());
    }
    let mut base = cfg.params();
    base.timing = timing.unwrap_or(base.timing);
    base.node_id = args.node_id.unwrap_or(base.node_id);
    base.seed = args.seed.unwrap_or(base.seed);
    base.sensor_frame_id = args.sensor_frame_id.unwrap_or(base.sensor_frame_id);
    let mut all = Vec::with_capacity(n);
    for (k, faults) in faults.into_iter().enumerate() {
        let node_id = u8::try_from(usize::from(base.node_id) + k)
            .ok()
            .filter(|&n| n <= 127)
            .with_context(|| format!("--axes {}: node ids beyond 127", args.axes))?;
        all.push(SimParams {
            node_id,
            seed: base.seed.wrapping_add(k as u64),
            sensor_frame_id: base.sensor_frame_id + k as u32,
            faults,
            ..base
        });
    }
    Ok(all)
}

fn parse_can_id(s: &str) -> Result<u32, String> {
    let parsed = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => u32::from_str_radix(hex, 16),
        None => s.parse(),
    };
    parsed.map_err(|e| format!("not a CAN id: {e}"))
}

/// A candump log of everything sent and received.
struct Dump {
    out: BufWriter<File>,
    iface: String,
}

impl Dump {
    fn write(&mut self, timestamp_ns: u64, event: &BusEvent) -> anyhow::Result<()> {
        let mut buf = [0u8; MAX_LINE];
        let n = write_line(&mut buf, timestamp_ns, &self.iface, event)?;
        self.out.write_all(&buf[..n])?;
        Ok(())
    }
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Where the node's output goes: data frames on the bus, error frames through a second raw socket
/// (SocketCanBus sends data frames only), everything into the candump log.
struct Sink {
    bus: SocketCanBus,
    iface: String,
    err_socket: Option<CanSocket>,
    dump: Option<Dump>,
    tx_full: u64,
    err_frames_refused: u64,
}

impl Sink {
    fn drain(&mut self, node: &mut SimNode) -> anyhow::Result<()> {
        while let Some(out) = node.pop() {
            let event = match out {
                SimOutput::Frame(f) => {
                    match self.bus.send(&f) {
                        Ok(()) => {}
                        Err(BusError::TxFull) => {
                            self.tx_full += 1;
                            continue;
                        }
                        Err(e) => return Err(e).context("sending"),
                    }
                    BusEvent::Frame(f)
                }
                SimOutput::Error(kind) => {
                    // Logged when it comes back: the bus socket receives the second socket's error frames.
                    self.send_error_frame(kind)?;
                    continue;
                }
            };
            if let Some(d) = &mut self.dump {
                d.write(wall_ns(), &event)?;
            }
        }
        Ok(())
    }

    fn send_error_frame(&mut self, kind: CanErrorKind) -> anyhow::Result<()> {
        if self.err_socket.is_none() {
            let s = CanSocket::open(&self.iface)
                .with_context(|| format!("opening a second socket on {}", self.iface))?;
            self.err_socket = Some(s);
        }
        let (class, data) = error_frame::encode(kind);
        let frame = CanErrorFrame::new_error(class, &data)
            .map_err(|e| anyhow::anyhow!("building an error frame: {e:?}"))?;
        if let Some(s) = &self.err_socket
            && let Err(e) = s.write_frame(&frame)
        {
            if self.err_frames_refused == 0 {
                tracing::warn!("the kernel refused an error frame from user space: {e}");
            }
            self.err_frames_refused += 1;
        }
        Ok(())
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .init();
    let deadline = match args.duration_s {
        // try_: a huge value would make `from_secs_f64` panic.
        Some(s) => match Duration::try_from_secs_f64(s) {
            Ok(d) if s > 0.0 => Some(d),
            _ => bail!("--duration-s must be a positive number of seconds, got {s}"),
        },
        None => None,
    };
    let ps = params(&args)?;
    let mut nodes = ps
        .iter()
        .map(SimNode::new)
        .collect::<Result<Vec<_>, _>>()
        .context("simulator parameters")?;
    install_signal_handlers()?;
    let options = SocketCanOptions {
        rx_buffer_bytes: Some(RX_BUFFER_BYTES),
        ..SocketCanOptions::default()
    };
    let bus = SocketCanBus::open(&args.iface, &options)?;
    let dump = match &args.candump {
        Some(path) => Some(Dump {
            out: BufWriter::new(
                File::create(path).with_context(|| format!("creating {}", path.display()))?,
            ),
            iface: args.iface.clone(),
        }),
        None => None,
    };
    let mut sink = Sink {
        bus,
        iface: args.iface.clone(),
        err_socket: None,
        dump,
        tx_full: 0,
        err_frames_refused: 0,
    };
    for p in &ps {
        tracing::info!(
            iface = %args.iface,
            node = p.node_id,
            sensor_frame = format!("0x{:03X}", p.sensor_frame_id),
            timing = ?p.timing,
            period_s = p.period_s,
            "sea-sim running"
        );
    }
    let start = Instant::now();
    let mono_ns = || start.elapsed().as_nanos() as u64;
    // The longest the loop sleeps: one period, so heartbeats and free-run steps stay on time.
    let tick = Duration::from_nanos(nodes[0].period_ns()).min(Duration::from_millis(1));
    for node in &mut nodes {
        node.poll(mono_ns());
        sink.drain(node)?;
    }
    let state = |n: &SimNode| (n.nmt_state(), n.power_state(), n.master_lost());
    let mut shown: Vec<_> = nodes.iter().map(state).collect();
    while !STOP.load(Ordering::SeqCst) && deadline.is_none_or(|d| start.elapsed() < d) {
        sink.bus.wait(tick)?;
        while let Some(r) = sink.bus.try_recv()? {
            if let Some(d) = &mut sink.dump {
                d.write(r.timestamp_ns.unwrap_or_else(wall_ns), &r.event)?;
            }
            if let BusEvent::Frame(f) = r.event {
                for node in &mut nodes {
                    node.handle(&f, mono_ns());
                    sink.drain(node)?;
                }
            }
        }
        for (k, node) in nodes.iter_mut().enumerate() {
            node.poll(mono_ns());
            sink.drain(node)?;
            let now_shown = state(node);
            if now_shown != shown[k] {
                // Times on the simulator's own clock (ms since it started), so a test can time the drive's
                // reaction without trusting its own (possibly emulated, slow) clock.
                let timed_out_ms = match node.consumer() {
                    ConsumerState::TimedOut { at_ns } => Some(at_ns as f64 * 1e-6),
                    _ => None,
                };
                tracing::info!(
                    axis = k + 1,
                    nmt = ?now_shown.0,
                    cia402 = ?now_shown.1,
                    master_lost = now_shown.2,
                    consumer_timed_out_ms = ?timed_out_ms,
                    state_since_ms = node.state_since_ns() as f64 * 1e-6,
                    sim_ms = node.now_ns() as f64 * 1e-6,
                    torque_actual_permille = node.torque_actual_permille(),
                    "drive state"
                );
                shown[k] = now_shown;
            }
        }
    }
    if let Some(d) = &mut sink.dump {
        d.out.flush()?;
    }
    for (k, node) in nodes.iter().enumerate() {
        let s = node.stats();
        tracing::info!(
            axis = k + 1,
            syncs = s.syncs,
            plant_steps = s.plant_steps,
            sensor_frames = s.sensor_frames,
            sensor_dropped = s.sensor_dropped,
            heartbeats = s.heartbeats,
            master_heartbeats = s.master_heartbeats,
            consumer_timeouts = s.consumer_timeouts,
            unsynced_steps = s.unsynced_steps,
            drive_frames_suppressed = s.drive_frames_suppressed,
            sdo_requests = s.sdo_requests,
            emcys = s.emcys,
            error_frames = s.error_frames,
            error_frames_refused = sink.err_frames_refused,
            tx_full = sink.tx_full,
            outbox_overflow = s.outbox_overflow,
            "sea-sim stopped"
        );
    }
    Ok(())
}
