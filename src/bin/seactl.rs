//! `seactl`: command and watch a running `sead` over its control socket (docs/control-socket.md).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand, ValueEnum};
use sead::io::can::candump;
use sead::service::mcap_frames::FrameMessage;
// What crosses the socket is the wire crate's (the same types sead and the bridge use).
use sead_wire::{GainKeys, Mode, Reply, Request, Status, TelemetryLine};

/// The socket of config/sim.toml, so that `seactl status` works with no flags next to the default daemon.
const DEFAULT_SOCKET: &str = "/tmp/sead.sock";

#[derive(Parser)]
#[command(name = "seactl", version, about = "Command and watch a running sead")]
struct Cli {
    /// The daemon's control socket (its configuration's socket.path).
    #[arg(long, default_value = DEFAULT_SOCKET, global = true)]
    socket: PathBuf,
    /// The axis (its `[[axis]] name`) that mode, force, sine, gains and tare address; needed when the
    /// daemon drives several. Enable, disable and reset act on every axis.
    #[arg(long, global = true)]
    axis: Option<String>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Tracking,
    ZeroForce,
    Impedance,
}

impl From<ModeArg> for Mode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Tracking => Mode::Tracking,
            ModeArg::ZeroForce => Mode::ZeroForce,
            ModeArg::Impedance => Mode::Impedance,
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// State, mode, cycle count, overruns, latencies, force and reference.
    Status {
        #[arg(long)]
        json: bool,
    },
    /// Enable the drive and start tracking.
    Enable,
    /// Zero torque and disable the drive.
    Disable,
    /// Clear a fault once its cause is gone (the drive stays disabled).
    Reset,
    /// Where the force reference comes from.
    Mode {
        mode: ModeArg,
        /// Impedance stiffness K (Nm/deg), default the paper's 0.035.
        #[arg(long)]
        stiffness: Option<f64>,
    },
    /// Track a constant force (N) through the setpoint prefilter.
    Force {
        newtons: f64,
        /// Hold the command lease (ms) and stay connected, renewing it, until interrupted; when seactl
        /// stops or stalls, the axis goes to the daemon's `on_lease_expired`.
        #[arg(long)]
        lease_ms: Option<u32>,
    },
    /// Track a sine.
    Sine {
        #[arg(long)]
        amp: f64,
        #[arg(long)]
        hz: f64,
        #[arg(long, default_value_t = 0.0)]
        offset: f64,
        /// As for `force`.
        #[arg(long)]
        lease_ms: Option<u32>,
    },
    /// Take the spring force zero from a 0.2 s average (drive disabled, joint still).
    Tare,
    /// Take (ms > 0) or release (0) the command lease on a connection of its own and keep it, renewing,
    /// until interrupted.
    Lease { ms: u32 },
    /// Retune the running controller (only the gains given change).
    Gains {
        #[arg(long)]
        wc: Option<f64>,
        #[arg(long)]
        wo: Option<f64>,
        #[arg(long)]
        alpha0: Option<f64>,
        #[arg(long)]
        kp: Option<f64>,
        #[arg(long)]
        ki: Option<f64>,
        #[arg(long)]
        kd: Option<f64>,
    },
    /// Record telemetry to a .csv or .mcap file (the format follows the extension; written by the daemon),
    /// or `record stop`.
    Record { file: String },
    /// Streamed setpoints for several axes in the same cycle: `NAME=NEWTONS ...`.
    Setpoints { forces: Vec<String> },
    /// A live line per axis: force, reference, error, latency.
    Watch {
        /// Samples per line update at 1 kHz.
        #[arg(long, default_value_t = 50)]
        decimation: u32,
    },
    /// The raw frames the loop sends and receives, one line each: CAN in candump's log format with a
    /// direction flag (`(t_s) canN ID#DATA T|R`, t_s the loop's time), EtherCAT as each drive's process
    /// data (`(t_s) ecat axisK tx|rx DATA wkc=W`).
    Frames {
        /// Stop after this many frames.
        #[arg(long)]
        count: Option<u64>,
        /// Print sead's JSON lines as they come.
        #[arg(long)]
        json: bool,
    },
}

fn connect(path: &Path) -> anyhow::Result<UnixStream> {
    UnixStream::connect(path)
        .with_context(|| format!("cannot reach sead at {} (is it running?)", path.display()))
}

/// The request line: per-axis requests carry `"axis"` when one was named.
fn encode(req: &Request, axis: Option<&str>) -> anyhow::Result<String> {
    let mut v = serde_json::to_value(req)?;
    if let (Some(name), true, Some(o)) = (axis, req.is_per_axis(), v.as_object_mut()) {
        o.insert("axis".into(), name.into());
    }
    Ok(serde_json::to_string(&v)?)
}

/// Send one request line on a fresh connection; the stream is left open for what follows the reply.
fn send(path: &Path, req: &Request, axis: Option<&str>) -> anyhow::Result<BufReader<UnixStream>> {
    let mut s = connect(path)?;
    writeln!(s, "{}", encode(req, axis)?)?;
    Ok(BufReader::new(s))
}

fn read_reply(line: &str) -> anyhow::Result<Reply> {
    let reply: Reply =
        serde_json::from_str(line).with_context(|| format!("unexpected answer {line:?}"))?;
    if !reply.ok {
        bail!("sead: {}", reply.error.unwrap_or_default());
    }
    Ok(reply)
}

fn request(path: &Path, req: Request, axis: Option<&str>) -> anyhow::Result<Reply> {
    let mut line = String::new();
    send(path, &req, axis)?.read_line(&mut line)?;
    read_reply(&line)
}

/// One connection that sends several requests and reads each reply.
struct Session<'a> {
    out: UnixStream,
    reader: BufReader<UnixStream>,
    axis: Option<&'a str>,
}

impl<'a> Session<'a> {
    fn open(path: &Path, axis: Option<&'a str>) -> anyhow::Result<Self> {
        let s = connect(path)?;
        Ok(Self {
            out: s.try_clone()?,
            reader: BufReader::new(s),
            axis,
        })
    }

    fn request(&mut self, req: &Request) -> anyhow::Result<Reply> {
        writeln!(self.out, "{}", encode(req, self.axis)?)?;
        let mut line = String::new();
        if self.reader.read_line(&mut line)? == 0 {
            bail!("sead closed the connection");
        }
        read_reply(&line)
    }
}

/// Take the lease, send `then` on the same connection, and keep renewing at a third of the lease until
/// interrupted (or the lease is lost).
fn hold_lease(
    path: &Path,
    axis: Option<&str>,
    ms: u32,
    then: Option<Request>,
) -> anyhow::Result<()> {
    let mut s = Session::open(path, axis)?;
    s.request(&Request::Lease { ms: Some(ms) })?;
    if let Some(req) = then {
        s.request(&req)?;
    }
    if ms == 0 {
        return Ok(());
    }
    eprintln!("holding the command lease ({ms} ms, renewed); interrupt to let it expire");
    let every = std::time::Duration::from_millis(u64::from(ms / 3).max(1));
    loop {
        std::thread::sleep(every);
        s.request(&Request::Renew {})
            .context("the lease was lost")?;
    }
}

/// `wc 10 wo 200 alpha0 1000000`: the keys `gains` takes for the running law.
fn gains_text(g: Option<&GainKeys>) -> String {
    let Some(g) = g else { return String::new() };
    g.entries()
        .iter()
        .filter_map(|(k, v)| v.map(|v| format!("{k} {v}")))
        .collect::<Vec<_>>()
        .join(" ")
}

fn print_status(s: &Status) {
    let fault = s
        .fault
        .as_deref()
        .map(|f| format!(" ({f})"))
        .unwrap_or_default();
    println!("state      {}{fault}", s.state);
    println!("mode       {}", s.mode);
    if let Some(law) = &s.law {
        println!("law        {law}  {}", gains_text(s.gains.as_ref()));
    }
    println!(
        "cycles     {}  overruns {}  missed periods {}  telemetry dropped {}",
        s.cycles, s.overruns, s.missed_periods, s.telemetry_dropped
    );
    println!(
        "force      {:.3} N   reference {:.3} N   command {:.5} Nm",
        s.force_n, s.reference_n, s.command_nm
    );
    println!(
        "smoothness command TV {:.3} Nm/s   at the torque limit {:.2} % of enabled cycles",
        s.cmd_tv_nm_per_s, s.at_limit_pct
    );
    for (name, p) in [
        ("wake", &s.wake_latency_us),
        ("compute", &s.compute_us),
        ("frame→cmd", &s.frame_to_command_us),
    ] {
        println!(
            "{name:<10} p50 {:.1} µs  p99 {:.1} µs  p99.9 {:.1} µs  max {:.1} µs",
            p.p50, p.p99, p.p999, p.max
        );
    }
    println!(
        "real-time  {}",
        if s.realtime {
            "yes"
        } else {
            "NO (unprivileged)"
        }
    );
    if let Some(r) = &s.recording {
        println!("recording  {r}");
    }
    let l = &s.lease;
    let who = match (l.holder, l.holder_pid) {
        (Some(h), Some(p)) => format!(" client {h} (pid {p})"),
        _ => String::new(),
    };
    match l.state.as_str() {
        "held" => println!(
            "lease      held by{who}, expires in {:.0} ms unless renewed; on expiry {}",
            l.expires_in_ms.unwrap_or(0.0),
            l.fallback
        ),
        "expired" => println!(
            "lease      EXPIRED ({}) from{who}: the axis went to {}; take a new lease or release it",
            l.reason.as_deref().unwrap_or("?"),
            l.fallback
        ),
        _ => println!("lease      none (on expiry: {})", l.fallback),
    }
    println!("clients    {} of {}", s.clients, s.max_clients);
    println!(
        "force zero {:.1} LSB ({:+.3} N from the configured zero; seactl tare re-takes it)",
        s.spring_zero_lsb, s.force_zero_n
    );
    if s.axes.len() > 1 {
        println!(
            "axes       (the per-axis lines above are {}'s)",
            s.axes[0].name
        );
        for a in &s.axes {
            let fault = a
                .fault
                .as_deref()
                .map(|f| format!(" ({f})"))
                .unwrap_or_default();
            println!(
                "  {:<10} {}{fault} {}  force {:8.3} N  reference {:8.3} N  command {:8.5} Nm  zero {:+.3} N{}",
                a.name,
                a.state,
                a.mode,
                a.force_n,
                a.reference_n,
                a.command_nm,
                a.force_zero_n,
                if a.drive_voltage_enabled {
                    ""
                } else {
                    "  NO VOLTAGE"
                }
            );
            if let Some(law) = &a.law {
                println!("  {:<10} law {law}  {}", "", gains_text(a.gains.as_ref()));
            }
        }
    }
}

/// One axis' live line.
fn watch_line(t: &TelemetryLine) -> String {
    let fault = t
        .fault
        .as_deref()
        .map(|f| format!(" ({f})"))
        .unwrap_or_default();
    format!(
        "{:<8} {:9.3} s {}{fault} {} | F {:7.2} N  ref {:7.2} N  err {:6.2} N | u {:7.4} Nm | wake {:6.1} µs  compute {:5.1} µs",
        t.axis,
        t.t_s,
        t.state,
        t.mode,
        t.force_n,
        t.ref_n,
        t.ref_n - t.force_n,
        t.cmd_nm,
        t.wake_latency_us,
        t.compute_us
    )
}

/// Every raw frame, one line each, until sead closes the connection or `count` were printed.
fn frames(path: &Path, count: Option<u64>, json: bool) -> anyhow::Result<()> {
    let mut lines = send(path, &Request::SubscribeFrames {}, None)?.lines();
    let first = lines.next().context("sead closed the connection")??;
    read_reply(&first)?;
    let mut out = std::io::stdout().lock();
    for (n, line) in lines.enumerate() {
        if count.is_some_and(|c| n as u64 >= c) {
            break;
        }
        let line = line?;
        if json {
            writeln!(out, "{line}")?;
            continue;
        }
        match serde_json::from_str::<FrameMessage>(&line)? {
            FrameMessage::Can(f) => {
                // candump's log format (error events as can-utils writes them), with the direction
                // flag cantools' log reader takes (T / R).
                let event = f
                    .event()
                    .with_context(|| format!("sead sent an unreadable frame line: {line}"))?;
                let mut buf = [0u8; candump::MAX_LINE];
                let t_ns = (f.t_s.max(0.0) * 1e9).round() as u64;
                let n = candump::write_line(&mut buf, t_ns, &format!("can{}", f.bus), &event)?;
                let text = std::str::from_utf8(&buf[..n])?.trim_end();
                let flag = if f.dir == "tx" { "T" } else { "R" };
                writeln!(out, "{text} {flag}")?
            }
            FrameMessage::ProcessData(p) => {
                let wkc = p
                    .working_counter
                    .map(|w| format!(" wkc={w}"))
                    .unwrap_or_default();
                let data = p.data.to_uppercase();
                writeln!(
                    out,
                    "({:.6}) ecat axis{} {} {data}{wkc}",
                    p.t_s, p.axis, p.dir
                )?
            }
        }
    }
    Ok(())
}

/// One line per axis, redrawn in place once every axis of a cycle has come.
fn watch(path: &Path, decimation: u32) -> anyhow::Result<()> {
    let mut lines = send(path, &Request::Subscribe { decimation }, None)?.lines();
    let first = lines.next().context("sead closed the connection")??;
    read_reply(&first)?;
    let mut block: Vec<(String, String)> = Vec::new();
    let mut drawn = 0;
    for line in lines {
        let t: TelemetryLine = serde_json::from_str(&line?)?;
        if block.first().is_some_and(|(a, _)| *a == t.axis) {
            // A new cycle: redraw the previous one over the lines drawn before.
            if drawn > 0 {
                eprint!("\x1b[{drawn}A");
            }
            for (_, l) in &block {
                eprintln!("\r\x1b[K{l}");
            }
            drawn = block.len();
            block.clear();
        }
        block.push((t.axis.clone(), watch_line(&t)));
    }
    bail!("sead closed the connection")
}

/// `NAME=NEWTONS` pairs → the setpoints request.
fn setpoints(forces: &[String]) -> anyhow::Result<Request> {
    let mut axes = std::collections::BTreeMap::new();
    for f in forces {
        let (name, n) = f
            .split_once('=')
            .with_context(|| format!("{f:?}: expected NAME=NEWTONS"))?;
        let n: f64 = n
            .parse()
            .with_context(|| format!("{f:?}: {n:?} is not a number of newtons"))?;
        axes.insert(name.to_string(), n);
    }
    if axes.is_empty() {
        bail!("setpoints needs at least one NAME=NEWTONS");
    }
    Ok(Request::Setpoints { axes })
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let sock = cli.socket.as_path();
    let axis = cli.axis.as_deref();
    match cli.cmd {
        Cmd::Status { json } => {
            let r = request(sock, Request::Status {}, axis)?;
            let s = r.status.context("status reply without a status")?;
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                print_status(&s);
            }
        }
        Cmd::Enable => _ = request(sock, Request::Enable {}, axis)?,
        Cmd::Disable => _ = request(sock, Request::Disable {}, axis)?,
        Cmd::Reset => _ = request(sock, Request::Reset {}, axis)?,
        Cmd::Mode { mode, stiffness } => {
            let req = Request::Mode {
                mode: mode.into(),
                stiffness_nm_per_deg: stiffness,
            };
            request(sock, req, axis)?;
        }
        Cmd::Force { newtons, lease_ms } => {
            let req = Request::Setpoint { force_n: newtons };
            match lease_ms {
                Some(ms) => hold_lease(sock, axis, ms, Some(req))?,
                None => _ = request(sock, req, axis)?,
            }
        }
        Cmd::Sine {
            amp,
            hz,
            offset,
            lease_ms,
        } => {
            let req = Request::Sine {
                amplitude_n: amp,
                frequency_hz: hz,
                offset_n: offset,
            };
            match lease_ms {
                Some(ms) => hold_lease(sock, axis, ms, Some(req))?,
                None => _ = request(sock, req, axis)?,
            }
        }
        Cmd::Lease { ms } => hold_lease(sock, axis, ms, None)?,
        Cmd::Tare => {
            request(sock, Request::Tare {}, axis)?;
            let s = request(sock, Request::Status {}, axis)?
                .status
                .context("status reply without a status")?;
            let (lsb, n) = s
                .axes
                .iter()
                .find(|a| Some(a.name.as_str()) == axis)
                .map_or((s.spring_zero_lsb, s.force_zero_n), |a| {
                    (a.spring_zero_lsb, a.force_zero_n)
                });
            println!("force zero: {lsb:.1} LSB ({n:+.3} N from the configured zero)");
        }
        Cmd::Gains {
            wc,
            wo,
            alpha0,
            kp,
            ki,
            kd,
        } => {
            let req = Request::Gains(GainKeys {
                wc,
                wo,
                alpha0,
                kp,
                ki,
                kd,
            });
            let r = request(sock, req, axis)?;
            if let Some(g) = r.gains {
                println!("applied: {}", serde_json::to_string(&g)?);
            }
        }
        Cmd::Record { file } if file == "stop" => _ = request(sock, Request::RecordStop {}, axis)?,
        Cmd::Record { file } => {
            let path = std::path::absolute(&file).with_context(|| file.clone())?;
            let req = Request::Record {
                path: path.display().to_string(),
            };
            request(sock, req, axis)?;
            println!("recording to {}", path.display());
        }
        Cmd::Setpoints { forces } => _ = request(sock, setpoints(&forces)?, axis)?,
        Cmd::Watch { decimation } => watch(sock, decimation)?,
        Cmd::Frames { count, json } => frames(sock, count, json)?,
    }
    Ok(())
}
