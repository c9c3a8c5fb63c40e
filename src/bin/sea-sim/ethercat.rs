//! `sea-sim ethercat`: emulated EtherCAT SubDevices (`sead::sim::ethercat::Esc`, `--axes N` of them in a
//! `Line`, position k − 1 for axis k) on a network interface through an AF_PACKET raw socket bound to
//! EtherType 0x88A4. Thin: arguments in, then a loop that hands each received frame and the monotonic
//! clock to the line (every ESC in order) and sends the reply back out of the same interface, as the last
//! SubDevice of a segment returns the frame. Frames the socket sees going out (its own replies) are
//! skipped. Timers (SM watchdog, SYNC0) run from `poll` between frames. Needs CAP_NET_RAW. SIGINT /
//! SIGTERM end it; SIGUSR1 makes one SubDevice (`--usr1-axis`, the first by default) drop out of OP (AL
//! status code 0x001A) at once. Each SM watchdog expiry is logged with the axis, its CLOCK_MONOTONIC time,
//! the time since the last frame and the drive's torque actual.
//!
//! Behind each ESC sits the simulated drive, sensor board and plant of `sea-sim run` (`SimDrive` over
//! `SimNode`, lockstep: one plant period per SYNC0 or per outputs buffer; axis k with seed `seed + k − 1`,
//! the config's `[faults]` on the first axis), or with `--demo` the small `DemoDrive`.

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};
use sead::io::ethercat::raw::RawSocket;
use sead::sim::SimParams;
use sead::sim::config::SimConfig;
use sead::sim::ethercat::demo::{self, DemoDrive};
use sead::sim::ethercat::sim_drive::sim_esc;
use sead::sim::ethercat::{AlStatusCode, Esc, EscApplication, FrameError, Line};

use crate::run::axis_of;

#[derive(clap::Args)]
pub struct Args {
    /// Network interface to put the simulated SubDevice on (e.g. one end of a veth pair).
    #[arg(long)]
    iface: String,
    /// Station alias (SII word 4, register 0x0012).
    #[arg(long, default_value_t = 0)]
    alias: u16,
    /// SubDevices on the segment (1..=8), each its own simulated drive, sensor board and plant, chained
    /// as a line: axis k at position k − 1 (sead's `ethercat_position`), seed `seed + k − 1`.
    #[arg(long, default_value_t = 1)]
    axes: usize,
    /// Which axis (1 = the first) SIGUSR1 takes out of OP.
    #[arg(long, default_value_t = 1)]
    usr1_axis: usize,
    /// Fault: one axis leaves OP for SAFE-OP with AL status code 0x001A, e.g. 'axis = 2, at_s = 3.0'
    /// (`axis` defaults to the first).
    #[arg(long, value_name = "FIELDS")]
    leave_op: Option<String>,
    /// Fault: drive fault on one axis, e.g. 'axis = 3, at_s = 6.0, code = 0x2310' (the `[faults]` entry
    /// of `sea-sim run`; a leading 'axis = k,' picks the axis, the first by default).
    #[arg(long, value_name = "FIELDS")]
    drive_fault: Option<String>,
    /// Fault: drop sensor samples on one axis, e.g. 'axis = 2, from_s = 2.0, to_s = 2.1'.
    #[arg(long, value_name = "FIELDS")]
    drop_sensor: Option<String>,
    /// Put the small demo application behind the ESC instead of the simulated drive and plant.
    #[arg(long)]
    demo: bool,
    /// The simulated drive and plant: the `sea-sim run` TOML (see tests/data/sea-sim.toml), its
    /// `[faults]` schedule included (drive fault, sensor drop/freeze/noise act on the EtherCAT inputs).
    #[arg(long, conflicts_with = "demo")]
    config: Option<std::path::PathBuf>,
    /// Seed of the simulated sensor noise (overrides the config's).
    #[arg(long)]
    seed: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Fault: the first SubDevice leaves OP for SAFE-OP with AL status code 0x001A at this time (s).
    #[arg(long, value_name = "S")]
    drop_out_of_op_at_s: Option<f64>,
    /// Fault: lose frames (no reply; at the first SubDevice, so the whole segment's) from this time (s)
    /// on, `--lose-frames-count` of them.
    #[arg(long, value_name = "S")]
    lose_frames_at_s: Option<f64>,
    #[arg(long, default_value_t = 1)]
    lose_frames_count: u32,
    /// Fault: freeze the first SubDevice's inputs from this time (s) on.
    #[arg(long, value_name = "S")]
    freeze_inputs_at_s: Option<f64>,
    /// Timing model: sample a frame's inputs after applying its outputs (the CAN simulator's lockstep, one
    /// period more optimistic than a real drive; for comparing the transports like for like).
    #[arg(long)]
    inputs_after_outputs: bool,
}

static STOP: AtomicBool = AtomicBool::new(false);
/// SIGUSR1: the SubDevice drops out of OP now (a test's fault injection on a running simulator).
static DROP_OUT: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

extern "C" fn on_usr1(_: libc::c_int) {
    DROP_OUT.store(true, Ordering::SeqCst);
}

/// CLOCK_MONOTONIC (ns): the log's time stamps, comparable with another process's on this machine.
use sead::os::now_ns as monotonic_ns;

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
    let usr1 = SigAction::new(
        SigHandler::Handler(on_usr1),
        SaFlags::empty(),
        SigSet::empty(),
    );
    // SAFETY: as above.
    unsafe { sigaction(Signal::SIGUSR1, &usr1) }.context("installing the SIGUSR1 handler")?;
    Ok(())
}

/// Seconds → ns for a time flag: finite, not negative, at most a day (and > 0 for the duration).
fn seconds(flag: &str, value: Option<f64>, positive: bool) -> anyhow::Result<Option<u64>> {
    let Some(s) = value else { return Ok(None) };
    if !s.is_finite() || !(0.0..=86_400.0).contains(&s) || (positive && s == 0.0) {
        bail!(
            "{flag} must be a finite number of seconds in {}..=86400, got {s}",
            if positive { "(0" } else { "[0" }
        );
    }
    Ok(Some((s * 1e9) as u64))
}

/// `--leave-op`'s fields.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct LeaveOp {
    axis: Option<usize>,
    at_s: f64,
}

/// A timed leave-OP: (axis 0-based, time ns).
fn leave_op(fields: Option<&str>, axes: usize) -> anyhow::Result<Option<(usize, u64)>> {
    let Some(fields) = fields else {
        return Ok(None);
    };
    #[derive(serde::Deserialize)]
    struct One {
        v: LeaveOp,
    }
    let one: One = toml::from_str(&format!("v = {{ {fields} }}"))
        .map_err(|e| anyhow::anyhow!("--leave-op '{fields}': {}", e.message()))?;
    let axis = one.v.axis.unwrap_or(1);
    if !(1..=axes).contains(&axis) {
        bail!("--leave-op: axis = {axis}: must be 1 to {axes} (--axes)");
    }
    let at = seconds("--leave-op at_s", Some(one.v.at_s), false)?.unwrap_or(0);
    Ok(Some((axis - 1, at)))
}

/// Fault injection on the running line, from the flags.
struct Schedule {
    drop_at: Option<u64>,
    leave_op: Option<(usize, u64)>,
    lose_at: Option<u64>,
    freeze_at: Option<u64>,
    end: Option<u64>,
    usr1_axis: usize,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    // Argument and config errors before the socket, so they show without CAP_NET_RAW.
    if !(1..=sead::io::actuator::MAX_AXES).contains(&args.axes) {
        bail!(
            "--axes {}: must be 1 to {}",
            args.axes,
            sead::io::actuator::MAX_AXES
        );
    }
    if !(1..=args.axes).contains(&args.usr1_axis) {
        bail!(
            "--usr1-axis {}: must be 1 to {} (--axes)",
            args.usr1_axis,
            args.axes
        );
    }
    let schedule = Schedule {
        end: seconds("--duration-s", args.duration_s, true)?,
        drop_at: seconds("--drop-out-of-op-at-s", args.drop_out_of_op_at_s, false)?,
        lose_at: seconds("--lose-frames-at-s", args.lose_frames_at_s, false)?,
        freeze_at: seconds("--freeze-inputs-at-s", args.freeze_inputs_at_s, false)?,
        leave_op: leave_op(args.leave_op.as_deref(), args.axes)?,
        usr1_axis: args.usr1_axis - 1,
    };
    if args.alias != 0 && !args.demo {
        bail!("--alias is only supported with --demo for now");
    }
    if args.alias != 0 && args.axes > 1 {
        bail!("--alias is for one SubDevice (--axes 1)");
    }
    if args.demo {
        if args.drive_fault.is_some() || args.drop_sensor.is_some() {
            bail!("--drive-fault and --drop-sensor act on the simulated drive, not --demo");
        }
        let mut cfg = demo::esc_config();
        cfg.sii.alias = args.alias;
        let mut escs = Vec::with_capacity(args.axes);
        for _ in 0..args.axes {
            let app = DemoDrive::new(demo::IDENTITY, demo::NAME);
            escs.push(Esc::new(&cfg, app).context("building the ESC")?);
        }
        serve(escs, &args, &schedule, "demo drive")
    } else {
        let mut base = match &args.config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                SimConfig::parse(&text)
                    .with_context(|| format!("parsing {}", path.display()))?
                    .params()
            }
            None => SimParams::default(),
        };
        if let Some(seed) = args.seed {
            base.seed = seed;
        }
        // The file's faults are the first axis'; the others start clean.
        let mut all: Vec<SimParams> = (0..args.axes)
            .map(|k| SimParams {
                seed: base.seed.wrapping_add(k as u64),
                faults: if k == 0 {
                    base.faults
                } else {
                    Default::default()
                },
                ..base
            })
            .collect();
        for (kind, fields) in [
            ("drive_fault", &args.drive_fault),
            ("drop_sensor", &args.drop_sensor),
        ] {
            if let Some(fields) = fields {
                let flag = || format!("--{}", kind.replace('_', "-"));
                let (axis, fields) = axis_of(fields, args.axes).with_context(flag)?;
                all[axis].faults = all[axis]
                    .faults
                    .with_flag(kind, &fields)
                    .with_context(flag)?;
            }
        }
        let mut escs = Vec::with_capacity(args.axes);
        for (k, params) in all.iter().enumerate() {
            escs.push(sim_esc(params).with_context(|| format!("building axis {}'s drive", k + 1))?);
        }
        serve(escs, &args, &schedule, "simulated drive + plant")
    }
}

fn serve<A: EscApplication>(
    mut escs: Vec<Esc<A>>,
    args: &Args,
    schedule: &Schedule,
    what: &str,
) -> anyhow::Result<()> {
    install_signal_handlers()?;
    for esc in &mut escs {
        esc.set_inputs_after_outputs(args.inputs_after_outputs);
    }
    let mut line = Line::new(escs).context("no SubDevice")?;
    let socket = RawSocket::open(&args.iface)
        .with_context(|| format!("AF_PACKET socket on '{}' (needs CAP_NET_RAW)", args.iface))?;
    eprintln!(
        "sea-sim ethercat: {} SubDevice(s) '{}' ({what}) on {} (EtherType 0x88A4)",
        line.len(),
        demo::ORDER,
        args.iface
    );
    let t0 = monotonic_ns();
    let elapsed = || monotonic_ns() - t0;
    let Schedule {
        mut drop_at,
        mut leave_op,
        mut lose_at,
        mut freeze_at,
        end,
        usr1_axis,
    } = *schedule;
    let mut buf = [0u8; 2048];
    let (mut replies, mut dropped) = (0u64, 0u64);
    let mut last_frame_ns = None::<u64>;
    let mut expiries = vec![0u64; line.len()];
    let leave = |line: &mut Line<A>, axis: usize| {
        if let Some(esc) = line.esc_mut(axis) {
            esc.drop_out_of_op(AlStatusCode::SYNC_ERROR);
            eprintln!(
                "sea-sim ethercat: fault: axis {} (position {axis}) left OP (0x001A)",
                axis + 1
            );
        }
    };
    while !STOP.load(Ordering::SeqCst) {
        let now = elapsed();
        if end.is_some_and(|e| now >= e) {
            break;
        }
        if drop_at.is_some_and(|t| now >= t) {
            drop_at = None;
            leave(&mut line, 0);
        }
        if DROP_OUT.swap(false, Ordering::SeqCst) {
            leave(&mut line, usr1_axis);
        }
        if let Some((axis, t)) = leave_op
            && now >= t
        {
            leave_op = None;
            leave(&mut line, axis);
        }
        if lose_at.is_some_and(|t| now >= t) {
            lose_at = None;
            if let Some(esc) = line.esc_mut(0) {
                esc.faults_mut().lose_frames = args.lose_frames_count;
            }
        }
        if freeze_at.is_some_and(|t| now >= t) {
            freeze_at = None;
            if let Some(esc) = line.esc_mut(0) {
                esc.faults_mut().freeze_inputs = true;
            }
        }
        // Wake for the next SYNC0 or at least every millisecond for the watchdog.
        let wait = line
            .next_sync0_ns()
            .map_or(1_000_000, |t| t.saturating_sub(now).min(1_000_000));
        socket.wait(wait);
        while let Some(n) = socket.recv(&mut buf).context("receiving")? {
            let now = elapsed();
            last_frame_ns = Some(t0 + now);
            match line.process_frame(&mut buf[..n], now) {
                Ok(len) => {
                    socket.send(&buf[..len]).context("sending a reply")?;
                    replies += 1;
                }
                Err(FrameError::Lost) => dropped += 1,
                Err(_) => dropped += 1,
            }
        }
        line.poll(elapsed());
        for (k, esc) in line.iter().enumerate() {
            let s = esc.stats();
            if s.watchdog_expiries > expiries[k] {
                expiries[k] = s.watchdog_expiries;
                let at = monotonic_ns();
                let since = last_frame_ns.map_or(0, |t| at - t);
                let torque = esc
                    .app()
                    .torque_actual()
                    .map_or("n/a".to_string(), |t| t.to_string());
                eprintln!(
                    "sea-sim ethercat: SM watchdog expired at monotonic {at} ns, {:.1} ms after the last frame: outputs safe, torque actual {torque} per mille, AL {} (axis {})",
                    since as f64 / 1e6,
                    esc.al_state(),
                    k + 1
                );
            }
        }
    }
    for (k, esc) in line.iter().enumerate() {
        let s = esc.stats();
        eprintln!(
            "sea-sim ethercat: axis {}: {replies} replies, {dropped} frames without reply, {} datagrams, AL {} ({}), {} watchdog expiries",
            k + 1,
            s.datagrams,
            esc.al_state(),
            esc.al_status_code(),
            s.watchdog_expiries
        );
    }
    Ok(())
}
