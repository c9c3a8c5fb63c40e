//! `sea-sim ethercat`: the emulated EtherCAT SubDevice (`sead::sim::ethercat::Esc`) on a network
//! interface through an AF_PACKET raw socket bound to EtherType 0x88A4. Thin: arguments in, then a loop
//! that hands each received frame and the monotonic clock to the ESC and sends its reply back out of the
//! same interface, as the last SubDevice of a segment returns the frame. Frames the socket sees going
//! out (its own replies) are skipped. Timers (SM watchdog, SYNC0) run from `poll` between frames.
//! Needs CAP_NET_RAW. SIGINT / SIGTERM end it.
//!
//! Behind the ESC sits the simulated drive, sensor board and plant of `sea-sim run` (`SimDrive` over
//! `SimNode`, default parameters, lockstep: one plant period per SYNC0 or per outputs buffer), or with
//! `--demo` the small `DemoDrive`.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};
use sead::sim::SimParams;
use sead::sim::config::SimConfig;
use sead::sim::ethercat::demo::{self, DemoDrive};
use sead::sim::ethercat::esc::ETHERTYPE_ECAT;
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
}

static STOP: AtomicBool = AtomicBool::new(false);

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

/// A raw AF_PACKET socket bound to one interface and EtherType 0x88A4.
struct RawSocket {
    fd: OwnedFd,
    ifindex: libc::c_int,
}

impl RawSocket {
    fn open(iface: &str) -> anyhow::Result<Self> {
        let name = std::ffi::CString::new(iface).context("interface name")?;
        // SAFETY: `name` is a valid NUL-terminated string.
        let ifindex = unsafe { libc::if_nametoindex(name.as_ptr()) };
        if ifindex == 0 {
            bail!(
                "no interface '{iface}': {}",
                std::io::Error::last_os_error()
            );
        }
        let proto = ETHERTYPE_ECAT.to_be();
        // SAFETY: plain socket(2) call; the result is checked.
        let fd = unsafe {
            libc::socket(
                libc::AF_PACKET,
                libc::SOCK_RAW | libc::SOCK_CLOEXEC,
                libc::c_int::from(proto),
            )
        };
        if fd < 0 {
            bail!(
                "AF_PACKET socket (needs CAP_NET_RAW): {}",
                std::io::Error::last_os_error()
            );
        }
        // SAFETY: `fd` is a fresh descriptor we own.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        let ifindex = ifindex as libc::c_int;
        let mut sll: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        sll.sll_family = libc::AF_PACKET as u16;
        sll.sll_protocol = proto;
        sll.sll_ifindex = ifindex;
        // SAFETY: `sll` is a valid sockaddr_ll of the size passed.
        let r = unsafe {
            libc::bind(
                fd.as_raw_fd(),
                (&sll as *const libc::sockaddr_ll).cast(),
                std::mem::size_of::<libc::sockaddr_ll>() as libc::socklen_t,
            )
        };
        if r < 0 {
            bail!("binding to '{iface}': {}", std::io::Error::last_os_error());
        }
        Ok(Self { fd, ifindex })
    }

    /// Wait up to `timeout` for a frame that arrived on the interface (not one we sent).
    fn recv(&self, buf: &mut [u8], timeout: Duration) -> anyhow::Result<Option<usize>> {
        let mut pfd = libc::pollfd {
            fd: self.fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos().into(),
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask.
        let n = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            return if e.kind() == std::io::ErrorKind::Interrupted {
                Ok(None)
            } else {
                Err(e.into())
            };
        }
        if n == 0 {
            return Ok(None);
        }
        let mut from: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        let mut len = std::mem::size_of::<libc::sockaddr_ll>() as libc::socklen_t;
        // SAFETY: `buf` and `from` are valid for the sizes passed.
        let got = unsafe {
            libc::recvfrom(
                self.fd.as_raw_fd(),
                buf.as_mut_ptr().cast(),
                buf.len(),
                libc::MSG_DONTWAIT,
                (&mut from as *mut libc::sockaddr_ll).cast(),
                &mut len,
            )
        };
        if got < 0 {
            let e = std::io::Error::last_os_error();
            return if e.kind() == std::io::ErrorKind::WouldBlock {
                Ok(None)
            } else {
                Err(e.into())
            };
        }
        if from.sll_pkttype == libc::PACKET_OUTGOING {
            return Ok(None);
        }
        Ok(Some(got as usize))
    }

    fn send(&self, frame: &[u8]) -> anyhow::Result<()> {
        let mut sll: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        sll.sll_family = libc::AF_PACKET as u16;
        sll.sll_protocol = ETHERTYPE_ECAT.to_be();
        sll.sll_ifindex = self.ifindex;
        sll.sll_halen = 6;
        sll.sll_addr[..6].copy_from_slice(&frame[..6]);
        // SAFETY: `frame` and `sll` are valid for the sizes passed.
        let n = unsafe {
            libc::sendto(
                self.fd.as_raw_fd(),
                frame.as_ptr().cast(),
                frame.len(),
                0,
                (&sll as *const libc::sockaddr_ll).cast(),
                std::mem::size_of::<libc::sockaddr_ll>() as libc::socklen_t,
            )
        };
        if n < 0 {
            bail!("sending a reply: {}", std::io::Error::last_os_error());
        }
        Ok(())
    }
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
    let socket = RawSocket::open(&args.iface)?;
    eprintln!(
        "sea-sim ethercat: SubDevice '{}' ({what}) on {} (EtherType 0x88A4)",
        demo::ORDER,
        args.iface
    );
    let start = Instant::now();
    let mut drop_at = seconds("--drop-out-of-op-at-s", args.drop_out_of_op_at_s, false)?;
    let mut lose_at = seconds("--lose-frames-at-s", args.lose_frames_at_s, false)?;
    let mut freeze_at = seconds("--freeze-inputs-at-s", args.freeze_inputs_at_s, false)?;
    let end = seconds("--duration-s", args.duration_s, true)?;
    let mut buf = [0u8; 2048];
    let (mut replies, mut dropped) = (0u64, 0u64);
    while !STOP.load(Ordering::SeqCst) {
        let now = start.elapsed().as_nanos() as u64;
        if end.is_some_and(|e| now >= e) {
            break;
        }
        if drop_at.is_some_and(|t| now >= t) {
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
        if let Some(n) = socket.recv(&mut buf, Duration::from_nanos(wait))? {
            let now = start.elapsed().as_nanos() as u64;
            match esc.process_frame(&mut buf[..n], now) {
                Ok(len) => {
                    socket.send(&buf[..len])?;
                    replies += 1;
                }
                Err(FrameError::Lost) => dropped += 1,
                Err(_) => dropped += 1,
            }
        }
        esc.poll(start.elapsed().as_nanos() as u64);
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
