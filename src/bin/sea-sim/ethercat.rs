//! `sea-sim ethercat`: the emulated EtherCAT SubDevice (`sead::sim::ethercat::Esc`) on a network
//! interface through an AF_PACKET raw socket bound to EtherType 0x88A4. Thin: arguments in, then a loop
//! that hands each received frame and the monotonic clock to the ESC and sends its reply back out of the
//! same interface, as the last SubDevice of a segment returns the frame. Frames the socket sees going
//! out (its own replies) are skipped. Timers (SM watchdog, SYNC0) run from `poll` between frames.
//! Needs CAP_NET_RAW. SIGINT / SIGTERM end it; SIGUSR1 makes the SubDevice drop out of OP (AL status
//! code 0x001A) at once. Each SM watchdog expiry is logged with its CLOCK_MONOTONIC time, the time since
//! the last frame and the drive's torque actual.
//!
//! Behind the ESC sits the simulated drive, sensor board and plant of `sea-sim run` (`SimDrive` over
//! `SimNode`, default parameters, lockstep: one plant period per SYNC0 or per outputs buffer), or with
//! `--demo` the small `DemoDrive`.

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};
use sead::io::ethercat::raw::RawSocket;
use sead::sim::SimParams;
use sead::sim::config::SimConfig;
use sead::sim::ethercat::demo::{self, DemoDrive};
use sead::sim::ethercat::sim_drive::sim_esc;
use sead::sim::ethercat::{AlStatusCode, Esc, EscApplication, FrameError};

#[derive(clap::Args)]
pub struct Args {
    /// Network interface to put the simulated SubDevice on (e.g. one end of a veth pair).
    #[arg(long)]
    iface: String,
    /// Station alias (SII word 4, register 0x0012).
    #[arg(long, default_value_t = 0)]
    alias: u16,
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
    /// Fault: leave OP for SAFE-OP with AL status code 0x001A at this time (s).
    #[arg(long, value_name = "S")]
    drop_out_of_op_at_s: Option<f64>,
    /// Fault: lose frames (no reply) from this time (s) on, `--lose-frames-count` of them.
    #[arg(long, value_name = "S")]
    lose_frames_at_s: Option<f64>,
    #[arg(long, default_value_t = 1)]
    lose_frames_count: u32,
    /// Fault: freeze the inputs from this time (s) on.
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
use sead::rt::os::now_ns as monotonic_ns;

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

pub fn main(args: Args) -> anyhow::Result<()> {
    // Argument and config errors before the socket, so they show without CAP_NET_RAW.
    seconds("--duration-s", args.duration_s, true)?;
    seconds("--drop-out-of-op-at-s", args.drop_out_of_op_at_s, false)?;
    seconds("--lose-frames-at-s", args.lose_frames_at_s, false)?;
    seconds("--freeze-inputs-at-s", args.freeze_inputs_at_s, false)?;
    if args.alias != 0 && !args.demo {
        bail!("--alias is only supported with --demo for now");
    }
    if args.demo {
        let mut cfg = demo::esc_config();
        cfg.sii.alias = args.alias;
        let app = DemoDrive::new(demo::IDENTITY, demo::NAME);
        let esc = Esc::new(&cfg, app).context("building the ESC")?;
        serve(esc, &args, "demo drive")
    } else {
        let mut params = match &args.config {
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
            params.seed = seed;
        }
        let esc = sim_esc(&params).context("building the simulated drive")?;
        serve(esc, &args, "simulated drive + plant")
    }
}

fn serve<A: EscApplication>(mut esc: Esc<A>, args: &Args, what: &str) -> anyhow::Result<()> {
    install_signal_handlers()?;
    esc.set_inputs_after_outputs(args.inputs_after_outputs);
    let socket = RawSocket::open(&args.iface)
        .with_context(|| format!("AF_PACKET socket on '{}' (needs CAP_NET_RAW)", args.iface))?;
    eprintln!(
        "sea-sim ethercat: SubDevice '{}' ({what}) on {} (EtherType 0x88A4)",
        demo::ORDER,
        args.iface
    );
    let t0 = monotonic_ns();
    let elapsed = || monotonic_ns() - t0;
    let mut drop_at = seconds("--drop-out-of-op-at-s", args.drop_out_of_op_at_s, false)?;
    let mut lose_at = seconds("--lose-frames-at-s", args.lose_frames_at_s, false)?;
    let mut freeze_at = seconds("--freeze-inputs-at-s", args.freeze_inputs_at_s, false)?;
    let end = seconds("--duration-s", args.duration_s, true)?;
    let mut buf = [0u8; 2048];
    let (mut replies, mut dropped) = (0u64, 0u64);
    let (mut last_frame_ns, mut expiries) = (None::<u64>, 0u64);
    while !STOP.load(Ordering::SeqCst) {
        let now = elapsed();
        if end.is_some_and(|e| now >= e) {
            break;
        }
        if drop_at.is_some_and(|t| now >= t) || DROP_OUT.swap(false, Ordering::SeqCst) {
            drop_at = None;
            esc.drop_out_of_op(AlStatusCode::SYNC_ERROR);
            eprintln!("sea-sim ethercat: fault: left OP (0x001A)");
        }
        if lose_at.is_some_and(|t| now >= t) {
            lose_at = None;
            esc.faults_mut().lose_frames = args.lose_frames_count;
        }
        if freeze_at.is_some_and(|t| now >= t) {
            freeze_at = None;
            esc.faults_mut().freeze_inputs = true;
        }
        // Wake for the next SYNC0 or at least every millisecond for the watchdog.
        let wait = esc
            .next_sync0_ns()
            .map_or(1_000_000, |t| t.saturating_sub(now).min(1_000_000));
        socket.wait(wait);
        while let Some(n) = socket.recv(&mut buf).context("receiving")? {
            let now = elapsed();
            last_frame_ns = Some(t0 + now);
            match esc.process_frame(&mut buf[..n], now) {
                Ok(len) => {
                    socket.send(&buf[..len]).context("sending a reply")?;
                    replies += 1;
                }
                Err(FrameError::Lost) => dropped += 1,
                Err(_) => dropped += 1,
            }
        }
        esc.poll(elapsed());
        let s = esc.stats();
        if s.watchdog_expiries > expiries {
            expiries = s.watchdog_expiries;
            let at = monotonic_ns();
            let since = last_frame_ns.map_or(0, |t| at - t);
            let torque = esc
                .app()
                .torque_actual()
                .map_or("n/a".to_string(), |t| t.to_string());
            eprintln!(
                "sea-sim ethercat: SM watchdog expired at monotonic {at} ns, {:.1} ms after the last frame: outputs safe, torque actual {torque} per mille, AL {}",
                since as f64 / 1e6,
                esc.al_state()
            );
        }
    }
    let s = esc.stats();
    eprintln!(
        "sea-sim ethercat: {replies} replies, {dropped} frames without reply, {} datagrams, AL {} ({}), {} watchdog expiries",
        s.datagrams,
        esc.al_state(),
        esc.al_status_code(),
        s.watchdog_expiries
    );
    Ok(())
}
