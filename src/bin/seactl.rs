//! `seactl`: command and watch a running `sead` over its control socket (docs/control-socket.md).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand, ValueEnum};
use sead::daemon::protocol::{Reply, Status, TelemetryLine};
use serde_json::json;

/// The socket of config/sim.toml, so that `seactl status` works with no flags next to the default daemon.
const DEFAULT_SOCKET: &str = "/tmp/sead.sock";

#[derive(Parser)]
#[command(name = "seactl", version, about = "Command and watch a running sead")]
struct Cli {
    /// The daemon's control socket (its configuration's socket.path).
    #[arg(long, default_value = DEFAULT_SOCKET, global = true)]
    socket: PathBuf,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Tracking,
    ZeroForce,
    Impedance,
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
    Force { newtons: f64 },
    /// Track a sine.
    Sine {
        #[arg(long)]
        amp: f64,
        #[arg(long)]
        hz: f64,
        #[arg(long, default_value_t = 0.0)]
        offset: f64,
    },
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
    /// Record telemetry to a CSV file (absolute path, written by the daemon), or `record stop`.
    Record { file: String },
    /// A live line: force, reference, error, latency.
    Watch {
        /// Samples per line update at 1 kHz.
        #[arg(long, default_value_t = 50)]
        decimation: u32,
    },
}

fn connect(path: &Path) -> anyhow::Result<UnixStream> {
    UnixStream::connect(path)
        .with_context(|| format!("cannot reach sead at {} (is it running?)", path.display()))
}

fn request(path: &Path, body: serde_json::Value) -> anyhow::Result<Reply> {
    let mut s = connect(path)?;
    writeln!(s, "{body}")?;
    let mut line = String::new();
    BufReader::new(s).read_line(&mut line)?;
    let reply: Reply =
        serde_json::from_str(&line).with_context(|| format!("unexpected answer {line:?}"))?;
    if !reply.ok {
        bail!("sead: {}", reply.error.unwrap_or_default());
    }
    Ok(reply)
}

fn print_status(s: &Status) {
    let fault = s
        .fault
        .as_deref()
        .map(|f| format!(" ({f})"))
        .unwrap_or_default();
    println!("state      {}{fault}", s.state);
    println!("mode       {}", s.mode);
    println!(
        "cycles     {}  overruns {}  missed periods {}  telemetry dropped {}",
        s.cycles, s.overruns, s.missed_periods, s.telemetry_dropped
    );
    println!(
        "force      {:.3} N   reference {:.3} N   command {:.5} Nm",
        s.force_n, s.reference_n, s.command_nm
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
}

fn watch(path: &Path, decimation: u32) -> anyhow::Result<()> {
    let mut s = connect(path)?;
    writeln!(
        s,
        "{}",
        json!({"cmd": "subscribe", "decimation": decimation})
    )?;
    let mut lines = BufReader::new(s).lines();
    let first = lines.next().context("sead closed the connection")??;
    let reply: Reply = serde_json::from_str(&first)?;
    if !reply.ok {
        bail!("sead: {}", reply.error.unwrap_or_default());
    }
    for line in lines {
        let t: TelemetryLine = serde_json::from_str(&line?)?;
        let fault = t.fault.map(|f| format!(" ({f})")).unwrap_or_default();
        eprint!(
            "\r\x1b[K{:9.3} s {}{fault} {} | F {:7.2} N  ref {:7.2} N  err {:6.2} N | u {:7.4} Nm | wake {:6.1} µs  compute {:5.1} µs",
            t.t_s,
            t.state,
            t.mode,
            t.force_n,
            t.ref_n,
            t.ref_n - t.force_n,
            t.cmd_nm,
            t.wake_latency_us,
            t.compute_us
        );
    }
    eprintln!();
    bail!("sead closed the connection")
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let sock = cli.socket.as_path();
    let simple = |cmd: &str| request(sock, json!({ "cmd": cmd })).map(|_| ());
    match cli.cmd {
        Cmd::Status { json } => {
            let r = request(sock, json!({"cmd": "status"}))?;
            let s = r.status.context("status reply without a status")?;
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                print_status(&s);
            }
        }
        Cmd::Enable => simple("enable")?,
        Cmd::Disable => simple("disable")?,
        Cmd::Reset => simple("reset")?,
        Cmd::Mode { mode, stiffness } => {
            let name = match mode {
                ModeArg::Tracking => "tracking",
                ModeArg::ZeroForce => "zero-force",
                ModeArg::Impedance => "impedance",
            };
            let mut body = json!({"cmd": "mode", "mode": name});
            if let Some(k) = stiffness {
                body["stiffness_nm_per_deg"] = json!(k);
            }
            request(sock, body)?;
        }
        Cmd::Force { newtons } => {
            request(sock, json!({"cmd": "setpoint", "force_n": newtons}))?;
        }
        Cmd::Sine { amp, hz, offset } => {
            request(
                sock,
                json!({"cmd": "sine", "amplitude_n": amp, "frequency_hz": hz, "offset_n": offset}),
            )?;
        }
        Cmd::Gains {
            wc,
            wo,
            alpha0,
            kp,
            ki,
            kd,
        } => {
            let mut body = json!({"cmd": "gains"});
            for (k, v) in [
                ("wc", wc),
                ("wo", wo),
                ("alpha0", alpha0),
                ("kp", kp),
                ("ki", ki),
                ("kd", kd),
            ] {
                if let Some(v) = v {
                    body[k] = json!(v);
                }
            }
            request(sock, body)?;
        }
        Cmd::Record { file } if file == "stop" => simple("record-stop")?,
        Cmd::Record { file } => {
            let path = std::path::absolute(&file).with_context(|| file.clone())?;
            request(
                sock,
                json!({"cmd": "record", "path": path.display().to_string()}),
            )?;
            println!("recording to {}", path.display());
        }
        Cmd::Watch { decimation } => watch(sock, decimation)?,
    }
    Ok(())
}
