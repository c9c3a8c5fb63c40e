//! (feature `ethercat-tests`, root) The `sead` binary with `config/ethercat.toml` against `sea-sim
//! ethercat` over the veth pair of `scripts/ethercat-tests.sh` (`SEAD_ETHERCAT_IFACE`): the drive in OP
//! and operation enabled in CST, `seactl status` enabled at ~1 kHz, the 20 N sine tracked (force RMSE
//! against the same run on the embedded simulator), SIGTERM → zero torque, drive disabled, segment to
//! INIT, exit 0. The simulator is the one the script started (it answers every MainDevice in turn).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn iface() -> String {
    std::env::var("SEAD_ETHERCAT_IFACE")
        .expect("SEAD_ETHERCAT_IFACE names the MainDevice's interface")
}

fn seactl(sock: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_seactl"))
        .arg("--socket")
        .arg(sock)
        .args(args)
        .output()
        .expect("seactl")
}

fn status(sock: &Path) -> Option<serde_json::Value> {
    let out = seactl(sock, &["status", "--json"]);
    out.status
        .success()
        .then(|| serde_json::from_slice(&out.stdout).expect("status JSON"))
}

/// Force RMSE against the reference (N) over the rows of a telemetry CSV, skipping the first `skip_s`.
fn rmse(csv: &Path, skip_s: f64) -> (f64, usize) {
    let text = std::fs::read_to_string(csv).expect("recording");
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let (t, r, f) = (col("t_s"), col("ref_n"), col("force_n"));
    let mut t0 = None;
    let (mut sum, mut n) = (0.0, 0usize);
    for l in lines {
        let v: Vec<f64> = l
            .split(',')
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        let t_s = v[t];
        let t0 = *t0.get_or_insert(t_s);
        if t_s - t0 < skip_s {
            continue;
        }
        sum += (v[r] - v[f]).powi(2);
        n += 1;
    }
    ((sum / n.max(1) as f64).sqrt(), n)
}

struct Run {
    sead: Child,
    sock: PathBuf,
}

/// `sead` on `config` (socket moved into `dir`, `edit` applied), running and enabled with > 1000 cycles.
fn start(
    dir: &Path,
    name: &str,
    config: &str,
    edit: impl Fn(String) -> String,
) -> (Run, serde_json::Value) {
    let sock = dir.join(format!("{name}.sock"));
    let cfg = dir.join(format!("{name}.toml"));
    let mut text = String::new();
    let mut table = String::new();
    for l in config.lines() {
        if l.starts_with('[') {
            table = l.to_string();
        }
        let line = match l.split('=').next().map(str::trim) {
            Some("path") if table == "[socket]" => format!("path = \"{}\"", sock.display()),
            Some("status_line") => "status_line = false".to_string(),
            _ => l.to_string(),
        };
        text.push_str(&line);
        text.push('\n');
    }
    std::fs::write(&cfg, edit(text)).expect("config");
    let sead = Command::new(env!("CARGO_BIN_EXE_sead"))
        .arg("--config")
        .arg(&cfg)
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn sead");
    let t = Instant::now();
    let mut json = serde_json::Value::Null;
    while t.elapsed() < Duration::from_secs(30) {
        if let Some(j) = status(&sock) {
            json = j;
            if json["state"] == "enabled" && json["cycles"].as_u64().is_some_and(|c| c > 1000) {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    (Run { sead, sock }, json)
}

impl Run {
    /// Record `seconds` of telemetry; the cycles counted over them.
    fn record(&self, csv: &Path, seconds: u64) -> u64 {
        let cycles = || {
            status(&self.sock)
                .and_then(|j| j["cycles"].as_u64())
                .unwrap_or(0)
        };
        let out = seactl(&self.sock, &["record", csv.to_str().expect("path")]);
        assert!(out.status.success(), "record: {out:?}");
        let (c0, t0) = (cycles(), Instant::now());
        std::thread::sleep(Duration::from_secs(seconds));
        let (c1, dt) = (cycles(), t0.elapsed().as_secs_f64());
        let out = seactl(&self.sock, &["record", "stop"]);
        assert!(out.status.success(), "record stop: {out:?}");
        ((c1 - c0) as f64 / dt) as u64
    }

    fn stop(self) -> (std::process::ExitStatus, String) {
        let pid = nix::unistd::Pid::from_raw(self.sead.id() as i32);
        nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).expect("SIGTERM");
        let out = self.sead.wait_with_output().expect("sead exit");
        (
            out.status,
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    }
}

#[test]
fn sead_over_ethercat_tracks_the_sine_and_stops_safely() {
    let dir = std::env::temp_dir().join(format!("sead-ecat-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");

    // The embedded simulator: the reference figure.
    let (run, json) = start(&dir, "sim", include_str!("../config/sim.toml"), |t| t);
    assert_eq!(json["state"], "enabled", "embedded: {json}");
    let csv_sim = dir.join("sim.csv");
    run.record(&csv_sim, 4);
    let (st, log) = run.stop();
    assert!(st.success(), "embedded run: {st:?} {log}");
    let (rmse_sim, n_sim) = rmse(&csv_sim, 0.5);

    // Over EtherCAT. This VM is not real-time and is shared: tolerate a few late frames in a row (a
    // robot PC keeps the shipped 2).
    let iface = iface();
    let (run, json) = start(&dir, "ecat", include_str!("../config/ethercat.toml"), |t| {
        t.replace("iface = \"ecA\"", &format!("iface = \"{iface}\""))
            .replace("lost_cycles = 2", "lost_cycles = 10")
            .replace("stale_cycles = 2", "stale_cycles = 10")
    });
    if json["state"] != "enabled" {
        let (_, log) = run.stop();
        panic!("not enabled over EtherCAT: {json}\n{log}");
    }
    assert_eq!(json["mode"], "tracking");
    let csv = dir.join("ecat.csv");
    let rate = run.record(&csv, 4);
    let after = status(&run.sock).expect("status");
    let (st, log) = run.stop();
    let (rmse_ecat, n) = rmse(&csv, 0.5);
    eprintln!(
        "20 N sine: force RMSE {rmse_ecat:.3} N over EtherCAT ({n} samples, {rate} cycles/s), {rmse_sim:.3} N embedded ({n_sim} samples)"
    );
    eprintln!(
        "over EtherCAT: compute {} µs, wake {} µs, overruns {}",
        after["compute_us"], after["wake_latency_us"], after["overruns"]
    );
    assert_eq!(after["state"], "enabled", "still enabled: {after}\n{log}");
    assert!(st.success(), "exit {st:?}: {log}");
    assert!(
        log.contains("SubDevice 0 in OP, cyclic synchronous torque"),
        "{log}"
    );
    assert!(
        log.contains("EtherCAT: zero torque, drive disabled, segment in INIT"),
        "{log}"
    );
    assert!(log.contains("stopped after"), "{log}");
    assert!(n > 3000, "{n} samples");
    assert!((900..=1100).contains(&rate), "{rate} cycles/s");
    assert!(
        rmse_ecat <= rmse_sim * 1.5 + 0.2,
        "RMSE {rmse_ecat:.3} N over EtherCAT vs {rmse_sim:.3} N embedded"
    );
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
