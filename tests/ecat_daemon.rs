//! (feature `ethercat-tests`, root) The `sead` binary with `config/ethercat.toml` against `sea-sim
//! ethercat` over the veth pair of `scripts/ethercat-tests.sh` (`SEAD_ETHERCAT_IFACE`): the drive in OP
//! and operation enabled in CST, `seactl status` enabled at ~1 kHz, the 20 N sine tracked (force RMSE
//! within 10 % of the same run on the embedded simulator, the simulator in the same timing model), SIGTERM
//! → zero torque, drive disabled, segment to INIT, exit 0; the SubDevice dropping out of OP (SIGUSR1 to
//! the simulator) → fault and zero torque, recovery to OP, reset + enable in the same process; SIGKILL
//! from enabled → the simulator's SM watchdog takes the torque to zero (time from its log); 10 s at
//! 1 kHz with no working-counter error (sead's link counts in its log). The simulator is the one the
//! script started (`SEAD_ESC_PID`, `SEAD_ESC_LOG`; it answers every MainDevice in turn). Six axes on one
//! segment (`config/exo-ethercat.toml` against the script's `sea-sim ethercat --axes 6`,
//! `SEAD_ETHERCAT6_IFACE` / `SEAD_ESC6_PID`): all six enabled, ~1000 cycles/s and no working-counter
//! error for 10 s, each axis tracking its sine as well as one drive alone; one SubDevice out of OP, or
//! a drive fault on one (a simulator this test starts on the spare pair, `SEAD_ETHERCAT_SPARE_IFACE` /
//! `_PEER`), → every axis at zero torque (policy "all") in the same cycle, exit 0 on SIGTERM.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use sead_test_support::process::{Sead, bin, seactl, seactl_ok, status, temp_dir, with_socket};

fn iface() -> String {
    std::env::var("SEAD_ETHERCAT_IFACE")
        .expect("SEAD_ETHERCAT_IFACE names the MainDevice's interface")
}

/// `run` if `json` shows it enabled; else the test fails with sead's log (`how`: what was tried).
fn enabled(run: Run, json: &serde_json::Value, how: &str) -> Run {
    if json["state"] != "enabled" {
        let (_, log) = run.stop();
        panic!("not enabled over EtherCAT{how}: {json}\n{log}");
    }
    run
}

/// `run` if `json` shows its six axes enabled; else the test fails with sead's log.
fn six_enabled(run: Run, json: &serde_json::Value) -> Run {
    if json["axes"]
        .as_array()
        .is_none_or(|a| a.len() != 6 || a.iter().any(|x| x["state"] != "enabled"))
    {
        let (_, log) = run.stop();
        panic!("six axes not enabled over EtherCAT: {json}\n{log}");
    }
    run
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
    sead: Sead,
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
    let text: String = with_socket(config, &sock)
        .lines()
        .map(|l| match l.split('=').next().map(str::trim) {
            Some("status_line") => "status_line = false\n".to_string(),
            _ => format!("{l}\n"),
        })
        .collect();
    std::fs::write(&cfg, edit(text)).expect("config");
    let sead = Sead::spawn(&cfg, &sock, &dir.join(format!("{name}.log")));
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
        seactl_ok(&self.sock, &["record", csv.to_str().expect("path")]);
        let (c0, t0) = (cycles(), Instant::now());
        std::thread::sleep(Duration::from_secs(seconds));
        let (c1, dt) = (cycles(), t0.elapsed().as_secs_f64());
        seactl_ok(&self.sock, &["record", "stop"]);
        ((c1 - c0) as f64 / dt) as u64
    }

    fn stop(self) -> (std::process::ExitStatus, String) {
        self.sead.stop()
    }
}

#[test]
fn sead_over_ethercat_tracks_the_sine_and_stops_safely() {
    let dir = temp_dir("ecat");

    // The embedded simulator: the reference figure.
    let (run, json) = start(&dir, "sim", include_str!("../config/sim.toml"), |t| t);
    assert_eq!(json["state"], "enabled", "embedded: {json}");
    // 8 s each: the figure's spread between runs is a few per cent on this shared VM.
    let csv_sim = dir.join("sim.csv");
    run.record(&csv_sim, 8);
    let (st, log) = run.stop();
    assert!(st.success(), "embedded run: {st:?} {log}");
    let (rmse_sim, n_sim) = rmse(&csv_sim, 0.5);

    // Over EtherCAT. This VM is not real-time and is shared: tolerate a few late frames in a row (a
    // robot PC keeps the shipped 2).
    // SM-synchronous (no SYNC0): with the script's simulator in the embedded simulator's timing model,
    // the transports compare like for like.
    let iface = iface();
    let (run, json) = start(&dir, "ecat", include_str!("../config/ethercat.toml"), |t| {
        t.replace("iface = \"ecA\"", &format!("iface = \"{iface}\""))
            .replace("lost_cycles = 2", "lost_cycles = 50")
            .replace("stale_cycles = 2", "stale_cycles = 50")
            .replace("dc_sync0 = true", "dc_sync0 = false")
            .replace("sm_watchdog_ms = 100", "sm_watchdog_ms = 1000")
    });
    let run = enabled(run, &json, "");
    assert_eq!(json["mode"], "tracking");
    let csv = dir.join("ecat.csv");
    let rate = run.record(&csv, 8);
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
    assert!(n > 7000, "{n} samples");
    assert!((900..=1100).contains(&rate), "{rate} cycles/s");
    // The script's simulator runs the embedded simulator's timing model (`--inputs-after-outputs`): the
    // same RMSE within 10 %.
    assert!(
        rmse_ecat <= rmse_sim * 1.10,
        "RMSE {rmse_ecat:.3} N over EtherCAT vs {rmse_sim:.3} N embedded"
    );

    // The shipped configuration, SYNC0 at the loop's period: the simulated drive applies its outputs
    // and samples on its own SYNC0, a real drive's timing, one period later than the embedded model.
    let (run, json) = ecat_config(&dir, "dc", false);
    let run = enabled(run, &json, " with DC");
    let csv = dir.join("dc.csv");
    let rate = run.record(&csv, 4);
    let mcap = dir.join("dc.mcap");
    run.record(&mcap, 2);
    let (st, log) = run.stop();
    let (rmse_dc, n) = rmse(&csv, 0.5);
    process_data_recorded(&mcap);
    eprintln!(
        "20 N sine with SYNC0: force RMSE {rmse_dc:.3} N ({n} samples, {rate} cycles/s; {:.0} % above embedded)",
        (rmse_dc / rmse_sim - 1.0) * 100.0
    );
    assert!(st.success(), "exit {st:?}: {log}");
    assert!(n > 3000, "{n} samples");
    assert!(
        rmse_dc <= rmse_sim * 1.5 + 0.2,
        "RMSE {rmse_dc:.3} N with SYNC0 vs {rmse_sim:.3} N embedded"
    );
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

/// An MCAP recording over EtherCAT holds the drive's process data of every recorded cycle: the outputs
/// written (controlword + target torque, 4 bytes) and the inputs back (17 bytes) with the exchange's
/// working counter (3: the drive read and written) and its DC system time, one period apart.
fn process_data_recorded(mcap: &Path) {
    use sead::service::mcap_frames::{PROCESS_DATA_TOPIC, ProcessDataMessage};
    let bytes = std::fs::read(mcap).expect("recording");
    let pd: Vec<ProcessDataMessage> =
        sead::service::mcap_read::read_topic(&bytes, PROCESS_DATA_TOPIC).expect("process data");
    let telemetry =
        sead::service::mcap_read::read_telemetry(&bytes, sead::io::actuator::Axis::FIRST)
            .expect("telemetry");
    let (first, last) = (
        telemetry.points[0].cycle,
        telemetry.points[telemetry.points.len() - 1].cycle,
    );
    let outputs: Vec<_> = pd.iter().filter(|m| m.dir == "tx").collect();
    let inputs: Vec<_> = pd.iter().filter(|m| m.dir == "rx").collect();
    let cycles = last - first + 1;
    eprintln!(
        "EtherCAT MCAP: {} output and {} input records for cycles {first}..={last}",
        outputs.len(),
        inputs.len()
    );
    assert!(cycles > 1000, "{cycles} cycles recorded");
    for k in first..=last {
        assert_eq!(
            outputs.iter().filter(|m| m.cycle == k).count(),
            1,
            "cycle {k}: one output record"
        );
    }
    assert!(outputs.iter().all(|m| m.data.len() == 2 * 4 && m.axis == 0));
    // An exchange may be lost on this shared VM: nearly every cycle has its inputs.
    assert!(
        inputs.len() as u64 >= cycles * 99 / 100,
        "{} inputs",
        inputs.len()
    );
    assert!(
        inputs
            .iter()
            .all(|m| m.data.len() == 2 * 17 && m.working_counter == Some(3)),
        "{:?}",
        inputs.iter().find(|m| m.working_counter != Some(3))
    );
    let dc: Vec<u64> = inputs.iter().filter_map(|m| m.dc_system_time_ns).collect();
    assert_eq!(dc.len(), inputs.len());
    let steps: Vec<u64> = dc.windows(2).map(|w| w[1].saturating_sub(w[0])).collect();
    let mut sorted = steps.clone();
    sorted.sort_unstable();
    let median = sorted[sorted.len() / 2];
    assert!(
        (900_000..=1_100_000).contains(&median),
        "DC system time advances by about one period per cycle: median step {median} ns"
    );
}

/// The simulator the script started (`SEAD_ESC_PID`) and its log (`SEAD_ESC_LOG`).
fn simulator() -> (nix::unistd::Pid, PathBuf) {
    let pid: i32 = std::env::var("SEAD_ESC_PID")
        .expect("SEAD_ESC_PID: the simulator's PID (scripts/ethercat-tests.sh)")
        .parse()
        .expect("a PID");
    let log = std::env::var("SEAD_ESC_LOG").expect("SEAD_ESC_LOG: the simulator's log");
    (nix::unistd::Pid::from_raw(pid), PathBuf::from(log))
}

/// `config/ethercat.toml` on the script's interface. This VM stalls everything for ~100 ms now and
/// then: unless `shipped_watchdog`, the drive's SM watchdog is 1 s so that a stall does not look like a
/// dead sead (the SIGKILL test keeps the shipped 100 ms).
fn ecat_config(dir: &Path, name: &str, shipped_watchdog: bool) -> (Run, serde_json::Value) {
    let iface = iface();
    start(dir, name, include_str!("../config/ethercat.toml"), |t| {
        let t = t
            .replace("iface = \"ecA\"", &format!("iface = \"{iface}\""))
            .replace("lost_cycles = 2", "lost_cycles = 50")
            .replace("stale_cycles = 2", "stale_cycles = 50");
        if shipped_watchdog {
            t
        } else {
            t.replace("sm_watchdog_ms = 100", "sm_watchdog_ms = 1000")
        }
    })
}

/// Wait up to `secs` for `pred` on the status.
fn wait_status(
    sock: &Path,
    secs: u64,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let t = Instant::now();
    let mut last = serde_json::Value::Null;
    while t.elapsed() < Duration::from_secs(secs) {
        if let Some(j) = status(sock) {
            if pred(&j) {
                return j;
            }
            last = j;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    last
}

/// CSV rows as (t_s, cmd_nm, state, fault).
fn rows(csv: &Path) -> Vec<(f64, f64, String, String)> {
    let text = std::fs::read_to_string(csv).expect("recording");
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let (t, c, s, f) = (col("t_s"), col("cmd_nm"), col("state"), col("fault"));
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (
                v[t].parse().unwrap_or(f64::NAN),
                v[c].parse().unwrap_or(f64::NAN),
                v[s].to_string(),
                v[f].to_string(),
            )
        })
        .collect()
}

#[test]
fn subdevice_dropping_out_of_op_faults_recovers_and_enables_again_in_the_same_process() {
    let dir = temp_dir("ecat-rec");
    let (sim, _) = simulator();
    let (run, json) = ecat_config(&dir, "rec", false);
    let run = enabled(run, &json, "");
    let pid = run.sead.id();
    let csv = dir.join("rec.csv");
    seactl_ok(&run.sock, &["record", csv.to_str().expect("path")]);
    std::thread::sleep(Duration::from_millis(500));
    // The SubDevice drops out of OP (SAFE-OP + AL status code 0x001A).
    nix::sys::signal::kill(sim, nix::sys::signal::Signal::SIGUSR1)
        .expect("SIGUSR1 to the simulator");
    let faulted = wait_status(&run.sock, 5, |j| j["state"] == "fault");
    assert_eq!(faulted["state"], "fault", "{faulted}");
    assert_eq!(faulted["command_nm"], 0.0, "{faulted}");
    assert_eq!(faulted["fault"], "drive-not-operational", "{faulted}");
    std::thread::sleep(Duration::from_millis(300));
    seactl_ok(&run.sock, &["record", "stop"]);
    let r = rows(&csv);
    let first = r
        .iter()
        .position(|row| row.2 == "fault")
        .expect("a faulted row in the recording");
    assert!(first > 100, "enabled before the drop ({first} rows)");
    assert_eq!(r[first - 1].2, "enabled", "the row before the fault");
    // Zero torque from the cycle that saw the SubDevice out of OP on, for as long as the fault holds.
    let nonzero = r[first..].iter().filter(|row| row.1 != 0.0).count();
    eprintln!(
        "left OP: fault '{}' at t = {:.3} s, command {} Nm in that cycle, {} later rows all zero: {}",
        r[first].3,
        r[first].0,
        r[first].1,
        r.len() - first,
        nonzero == 0
    );
    assert_eq!(nonzero, 0, "torque after the fault");

    // The recovery thread brings the segment back; a reset is refused (the fault kept) until then.
    let t = Instant::now();
    let mut back = serde_json::Value::Null;
    while t.elapsed() < Duration::from_secs(10) {
        let _ = seactl(&run.sock, &["reset"]);
        back = status(&run.sock).unwrap_or_default();
        if back["state"] == "disabled" {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(back["state"], "disabled", "reset after recovery: {back}");
    let out = seactl(&run.sock, &["enable"]);
    assert!(out.status.success(), "enable: {out:?}");
    let enabled = wait_status(&run.sock, 5, |j| j["state"] == "enabled");
    assert_eq!(enabled["state"], "enabled", "enabled again: {enabled}");
    eprintln!(
        "recovered, reset and enabled {:.2} s after the drop",
        t.elapsed().as_secs_f64() + 0.3
    );
    // The first second after the enable is the controller taking up the sine from where the joint was.
    let csv2 = dir.join("rec2.csv");
    run.record(&csv2, 4);
    let (rmse_after, n) = rmse(&csv2, 1.0);
    assert_eq!(run.sead.id(), pid, "the same sead process");
    let (st, log) = run.stop();
    eprintln!("20 N sine after the recovery: RMSE {rmse_after:.3} N over {n} samples");
    assert!(st.success(), "exit {st:?}: {log}");
    assert!(log.contains("segment back in OP"), "{log}");
    assert!(log.contains("1 recoveries"), "{log}");
    assert!(n > 2500, "{n} samples");
    assert!(
        rmse_after < 3.0,
        "tracking after recovery: RMSE {rmse_after:.3} N"
    );
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

#[test]
fn sigkill_from_enabled_the_drive_watchdog_stops_the_torque() {
    let dir = temp_dir("ecat-kill");
    let (_, sim_log) = simulator();
    let (run, json) = ecat_config(&dir, "kill", true);
    let run = enabled(run, &json, "");
    // Torque flowing: the sine's command is not zero most of the time.
    let j = wait_status(&run.sock, 5, |j| {
        j["command_nm"].as_f64().is_some_and(|c| c.abs() > 1e-3)
    });
    assert!(
        j["command_nm"].as_f64().is_some_and(|c| c.abs() > 1e-3),
        "{j}"
    );
    let before = std::fs::read_to_string(&sim_log).expect("simulator log");
    let expiries_before = before.matches("SM watchdog expired").count();
    let killed_at = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).expect("clock");
    let killed_ns = killed_at.tv_sec() as u64 * 1_000_000_000 + killed_at.tv_nsec() as u64;
    run.sead.kill();
    // The configured SM watchdog is 100 ms; the simulator logs its expiry.
    let t = Instant::now();
    let mut line = None;
    while t.elapsed() < Duration::from_secs(3) && line.is_none() {
        std::thread::sleep(Duration::from_millis(50));
        let text = std::fs::read_to_string(&sim_log).expect("simulator log");
        line = text
            .lines()
            .filter(|l| l.contains("SM watchdog expired"))
            .nth(expiries_before)
            .map(str::to_string);
    }
    let line = line.expect("the simulator's SM watchdog expired after SIGKILL");
    let at: u64 = line
        .split("monotonic ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .expect("time stamp");
    let after_kill_ms = (at as f64 - killed_ns as f64) / 1e6;
    eprintln!("SIGKILL → {line} ({after_kill_ms:.1} ms after the kill)");
    assert!(line.contains("torque actual 0 per mille"), "{line}");
    assert!(
        (0.0..=150.0).contains(&after_kill_ms),
        "watchdog {after_kill_ms:.1} ms after the kill (configured 100 ms)"
    );
    let _ = std::fs::remove_file(&run.sock);
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

#[test]
fn ten_seconds_of_process_data_at_1_khz_without_a_working_counter_error() {
    let dir = temp_dir("ecat-10s");
    let (run, json) = ecat_config(&dir, "wkc", false);
    let run = enabled(run, &json, "");
    let c0 = json["cycles"].as_u64().expect("cycles");
    let t0 = Instant::now();
    // A little over 10 s: ≥ 10 000 cycles at 1000 - 1 % per second.
    std::thread::sleep(Duration::from_millis(10_200));
    let j = status(&run.sock).expect("status");
    let dt = t0.elapsed().as_secs_f64();
    let cycles = j["cycles"].as_u64().expect("cycles") - c0;
    let rate = cycles as f64 / dt;
    let (st, log) = run.stop();
    let stats = log
        .lines()
        .find(|l| l.contains("working-counter errors"))
        .unwrap_or_else(|| panic!("link counts in the log: {log}"))
        .to_string();
    // Frames later than pdu_timeout_us are counted as lost (this shared VM delays veth's softirq now and
    // then); a burst of them is a link fault the loop latches, but the exchange and its working counter
    // go on every cycle: what this test is about.
    eprintln!(
        "{cycles} cycles in {dt:.2} s ({rate:.1}/s), state {} ({}); {stats}",
        j["state"], j["fault"]
    );
    assert!(st.success(), "exit {st:?}: {log}");
    assert!(cycles >= 10_000, "{cycles} cycles");
    assert!((990.0..=1010.0).contains(&rate), "{rate:.1} cycles/s");
    assert!(stats.contains(" 0 working-counter errors"), "{stats}");
    assert!(stats.contains(" 0 not in OP"), "{stats}");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

/// `config/exo-ethercat.toml` on the script's six-SubDevice segment, tolerant of this VM's stalls as
/// `ecat_config` is.
fn exo_config(dir: &Path, name: &str) -> (Run, serde_json::Value) {
    let iface = std::env::var("SEAD_ETHERCAT6_IFACE")
        .expect("SEAD_ETHERCAT6_IFACE names the six-axis segment's interface");
    exo_config_on(dir, name, &iface)
}

fn exo_config_on(dir: &Path, name: &str, iface: &str) -> (Run, serde_json::Value) {
    let (run, json) = start(
        dir,
        name,
        include_str!("../config/exo-ethercat.toml"),
        |t| {
            t.replace("iface = \"ecA\"", &format!("iface = \"{iface}\""))
                .replace("lost_cycles = 2", "lost_cycles = 50")
                .replace("stale_cycles = 2", "stale_cycles = 50")
                .replace("sm_watchdog_ms = 100", "sm_watchdog_ms = 1000")
        },
    );
    let all = wait_status(&run.sock, 10, |j| {
        j["axes"]
            .as_array()
            .is_some_and(|a| a.len() == 6 && a.iter().all(|x| x["state"] == "enabled"))
    });
    let _ = json;
    (run, all)
}

/// Per axis (the CSV's `axis` column): force RMSE against the reference (N) and the sample count,
/// skipping the first `skip_s`.
fn rmse_per_axis(csv: &Path, skip_s: f64) -> Vec<(f64, usize)> {
    let text = std::fs::read_to_string(csv).expect("recording");
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let (t, r, f, a) = (col("t_s"), col("ref_n"), col("force_n"), col("axis"));
    let mut acc = vec![(0.0f64, 0usize); 8];
    let mut t0 = None;
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        let num = |i: usize| v[i].parse::<f64>().unwrap_or(f64::NAN);
        let t_s = num(t);
        let t0 = *t0.get_or_insert(t_s);
        if t_s - t0 < skip_s {
            continue;
        }
        let axis: usize = v[a].parse().expect("axis index");
        acc[axis].0 += (num(r) - num(f)).powi(2);
        acc[axis].1 += 1;
    }
    acc.into_iter()
        .take_while(|(_, n)| *n > 0)
        .map(|(sum, n)| ((sum / n as f64).sqrt(), n))
        .collect()
}

#[test]
fn six_axes_on_one_segment_run_at_1_khz_without_a_working_counter_error() {
    let dir = temp_dir("ecat-exo");
    // The reference figure: one drive over EtherCAT, the same shipped timing (SYNC0) and simulator model.
    let (run, json) = ecat_config(&dir, "one", false);
    assert_eq!(json["state"], "enabled", "one drive: {json}");
    let csv_one = dir.join("one.csv");
    run.record(&csv_one, 6);
    let (st, log) = run.stop();
    assert!(st.success(), "one-drive run: {st:?} {log}");
    let (rmse_one, n_one) = rmse(&csv_one, 0.5);
    eprintln!(
        "one drive over EtherCAT: 20 N sine, force RMSE {rmse_one:.3} N over {n_one} samples"
    );

    let (run, json) = exo_config(&dir, "exo");
    let run = six_enabled(run, &json);
    let c0 = json["cycles"].as_u64().expect("cycles");
    let m0 = json["missed_periods"].as_u64().expect("missed_periods");
    let t0 = Instant::now();
    let csv = dir.join("exo.csv");
    // A little over 10 s: ≥ 10 000 cycles at 1000 - 1 % per second.
    let rate_recorded = run.record(&csv, 10);
    std::thread::sleep(Duration::from_millis(200));
    let j = status(&run.sock).expect("status");
    let dt = t0.elapsed().as_secs_f64();
    let cycles = j["cycles"].as_u64().expect("cycles") - c0;
    let missed = j["missed_periods"].as_u64().expect("missed_periods") - m0;
    let rate = cycles as f64 / dt;
    let grid = (cycles + missed) as f64 / dt;
    let (st, log) = run.stop();
    let stats = log
        .lines()
        .find(|l| l.contains("working-counter errors"))
        .unwrap_or_else(|| panic!("link counts in the log: {log}"))
        .to_string();
    let per_axis = rmse_per_axis(&csv, 0.5);
    eprintln!(
        "six axes over EtherCAT: {cycles} cycles in {dt:.2} s ({rate:.1}/s; {rate_recorded}/s while recording), {missed} periods skipped by overruns (cycles + skipped: {grid:.1}/s), compute {} µs, wake {} µs, overruns {}; {stats}",
        j["compute_us"], j["wake_latency_us"], j["overruns"]
    );
    for (k, (e, n)) in per_axis.iter().enumerate() {
        eprintln!(
            "  axis {k} ({}): 20 N sine, force RMSE {e:.3} N over {n} samples",
            j["axes"][k]["name"]
        );
    }
    assert!(st.success(), "exit {st:?}: {log}");
    for (k, a) in j["axes"].as_array().expect("axes").iter().enumerate() {
        assert_eq!(a["state"], "enabled", "axis {k} after 10 s: {j}");
    }
    assert!(
        log.contains("hip_l = SubDevice 0, hip_r = SubDevice 1, knee_l = SubDevice 2, knee_r = SubDevice 3, ankle_l = SubDevice 4, ankle_r = SubDevice 5 in OP"),
        "{log}"
    );
    assert!(stats.contains("6 drives"), "{stats}");
    assert!(stats.contains(" 0 working-counter errors"), "{stats}");
    assert!(stats.contains(" 0 not in OP"), "{stats}");
    assert!(
        log.contains("EtherCAT: zero torque, drive disabled on all 6 axes, segment in INIT"),
        "{log}"
    );
    // The loop stays on its 1 kHz grid (cycles run + periods an overrun skipped, within 1 %); the cycles
    // run themselves within 1 % unless this shared VM stalled the loop (each stall of more than a period
    // is an overrun that skips periods, counted in status): then within 3 %, and said so.
    assert!((990.0..=1010.0).contains(&grid), "{grid:.1} periods/s");
    if rate < 990.0 {
        eprintln!(
            "noise-bound: {rate:.1} cycles/s, {missed} periods skipped by {} overruns (a loaded 2-core VM)",
            j["overruns"]
        );
    }
    assert!((970.0..=1010.0).contains(&rate), "{rate:.1} cycles/s");
    assert!(cycles >= 9_700, "{cycles} cycles");
    // Each axis tracks its own plant's sine about as well as one drive alone on the segment does. The
    // bound is 30 %: the one-drive figure itself moves by ~15 % from run to run on a shared VM (1.57 N on
    // CI, 1.79-1.83 N here, the same code), and the six axes run at another time, with their own seeds;
    // an axis driving another's drive or not tracking at all is off by tens of N. It does not resolve a
    // period of delay (~6 %); the one-drive tests bound that against the embedded simulator.
    assert_eq!(per_axis.len(), 6, "{per_axis:?}");
    let worst = per_axis.iter().map(|(e, _)| *e).fold(0.0, f64::max);
    eprintln!("  worst axis / one drive alone: {:.2}", worst / rmse_one);
    // And against the six axes' median, measured in the same run under the same noise: an axis worse
    // than its peers by more than 15 % is that axis' problem, not the machine's (CI: 1.04 at most).
    let mut sorted: Vec<f64> = per_axis.iter().map(|(e, _)| *e).collect();
    sorted.sort_by(f64::total_cmp);
    let median = (sorted[2] + sorted[3]) / 2.0;
    for (k, (e, n)) in per_axis.iter().enumerate() {
        assert!(*n > 9000, "axis {k}: {n} samples");
        assert!(
            *e <= rmse_one * 1.30,
            "axis {k}: RMSE {e:.3} N, one drive alone {rmse_one:.3} N"
        );
        assert!(
            *e <= median * 1.15,
            "axis {k}: RMSE {e:.3} N, the six axes' median {median:.3} N"
        );
    }
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

/// CSV rows as (t_s, cmd_nm, state, fault, axis).
fn axis_rows(csv: &Path) -> Vec<(f64, f64, String, String, usize)> {
    let text = std::fs::read_to_string(csv).expect("recording");
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let (t, c, s, f, a) = (
        col("t_s"),
        col("cmd_nm"),
        col("state"),
        col("fault"),
        col("axis"),
    );
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (
                v[t].parse().unwrap_or(f64::NAN),
                v[c].parse().unwrap_or(f64::NAN),
                v[s].to_string(),
                v[f].to_string(),
                v[a].parse().unwrap_or(usize::MAX),
            )
        })
        .collect()
}

#[test]
fn six_axes_one_subdevice_out_of_op_stops_every_axis() {
    let dir = temp_dir("ecat-exo-fault");
    let sim: i32 = std::env::var("SEAD_ESC6_PID")
        .expect("SEAD_ESC6_PID: the six-axis simulator's PID (scripts/ethercat-tests.sh)")
        .parse()
        .expect("a PID");
    let (run, json) = exo_config(&dir, "exof");
    let run = six_enabled(run, &json);
    let csv = dir.join("exof.csv");
    seactl_ok(&run.sock, &["record", csv.to_str().expect("path")]);
    std::thread::sleep(Duration::from_millis(500));
    // The script's simulator takes its third SubDevice (knee_l) out of OP on SIGUSR1.
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(sim),
        nix::sys::signal::Signal::SIGUSR1,
    )
    .expect("SIGUSR1 to the six-axis simulator");
    let faulted = wait_status(&run.sock, 5, |j| {
        j["axes"]
            .as_array()
            .is_some_and(|a| a.iter().all(|x| x["state"] == "fault"))
    });
    std::thread::sleep(Duration::from_millis(300));
    seactl_ok(&run.sock, &["record", "stop"]);
    let (st, log) = run.stop();
    assert!(st.success(), "exit {st:?}: {log}");
    let axes = faulted["axes"].as_array().expect("axes");
    for (k, a) in axes.iter().enumerate() {
        assert_eq!(a["state"], "fault", "axis {k}: {faulted}");
        assert_eq!(a["command_nm"], 0.0, "axis {k}: {faulted}");
    }
    // knee_l's own cause: a SubDevice out of OP is `drive-not-operational` (reset after the recovery);
    // the others stop as its peers in that cycle.
    every_axis_stops_with(
        &csv,
        2,
        "drive-not-operational",
        "one SubDevice (knee_l) out of OP",
    );
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

/// The recording of a fault on axis `faulted` (own cause `cause`) under policy "all": per axis the first
/// faulted row, every row after it at zero torque, all six in the same cycle (or the next), the faulted
/// axis its own cause and every other `peer-fault`.
fn every_axis_stops_with(csv: &Path, faulted: usize, cause: &str, what: &str) {
    let rows = axis_rows(csv);
    let mut first = Vec::new();
    for k in 0..6 {
        let r: Vec<_> = rows.iter().filter(|row| row.4 == k).collect();
        let i = r
            .iter()
            .position(|row| row.2 == "fault")
            .unwrap_or_else(|| panic!("axis {k}: no faulted row"));
        assert!(i > 100, "axis {k} enabled before the fault ({i} rows)");
        assert_eq!(r[i - 1].2, "enabled", "axis {k}: the row before the fault");
        let nonzero = r[i..].iter().filter(|row| row.1 != 0.0).count();
        assert_eq!(nonzero, 0, "axis {k}: torque after the fault");
        first.push((r[i].0, r[i].3.clone()));
    }
    eprintln!("{what}: first faulted row per axis (t_s, fault): {first:?}");
    let t_first = first.iter().map(|f| f.0).fold(f64::INFINITY, f64::min);
    for (k, (t, _)) in first.iter().enumerate() {
        assert!(
            *t - t_first <= 0.0021,
            "axis {k} faulted at {t}, the first at {t_first}"
        );
    }
    assert_eq!(
        first[faulted].1, cause,
        "axis {faulted}'s own cause: {first:?}"
    );
    for (k, f) in first.iter().enumerate().filter(|(k, _)| *k != faulted) {
        assert_eq!(f.1, "peer-fault", "axis {k}: {first:?}");
    }
}

/// A simulator this test starts (on the script's spare veth pair), stopped when dropped.
struct OwnSimulator(std::process::Child);

impl Drop for OwnSimulator {
    fn drop(&mut self) {
        let pid = nix::unistd::Pid::from_raw(self.0.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let _ = self.0.wait();
    }
}

#[test]
fn six_axes_a_drive_fault_on_one_stops_every_axis() {
    let dir = temp_dir("ecat-exo-drive");
    let iface = std::env::var("SEAD_ETHERCAT_SPARE_IFACE").expect(
        "SEAD_ETHERCAT_SPARE_IFACE: a veth end with nothing on it (scripts/ethercat-tests.sh)",
    );
    let peer = std::env::var("SEAD_ETHERCAT_SPARE_PEER").expect("SEAD_ETHERCAT_SPARE_PEER");
    // knee_r's drive faults (CiA 402 FAULT, error code 0x2310) 12 s after the simulator starts: sead is
    // enabled by then (asserted below through the recording).
    let log = dir.join("sim.log");
    let sim = OwnSimulator(
        Command::new(bin("sea-sim"))
            .args([
                "ethercat",
                "--iface",
                &peer,
                "--axes",
                "6",
                "--inputs-after-outputs",
            ])
            .args(["--drive-fault", "axis = 4, at_s = 12.0"])
            .stderr(std::fs::File::create(&log).expect("log"))
            .spawn()
            .expect("spawn sea-sim ethercat"),
    );
    // SCHED_FIFO 70 as the script gives its simulators (root): at normal priority a loaded machine makes
    // it answer late, and frames lost in a row are a fault of their own. Without the privilege it runs as
    // it is.
    let param = libc::sched_param { sched_priority: 70 };
    // SAFETY: the PID of our own child and a valid sched_param.
    let _ = unsafe { libc::sched_setscheduler(sim.0.id() as i32, libc::SCHED_FIFO, &param) };
    std::thread::sleep(Duration::from_millis(300));
    let (run, json) = exo_config_on(&dir, "exod", &iface);
    let run = six_enabled(run, &json);
    let csv = dir.join("exod.csv");
    seactl_ok(&run.sock, &["record", csv.to_str().expect("path")]);
    let faulted = wait_status(&run.sock, 15, |j| {
        j["axes"]
            .as_array()
            .is_some_and(|a| a.iter().all(|x| x["state"] == "fault"))
    });
    std::thread::sleep(Duration::from_millis(300));
    seactl_ok(&run.sock, &["record", "stop"]);
    let (st, log) = run.stop();
    assert!(st.success(), "exit {st:?}: {log}");
    for (k, a) in faulted["axes"].as_array().expect("axes").iter().enumerate() {
        assert_eq!(a["state"], "fault", "axis {k}: {faulted}");
        assert_eq!(a["command_nm"], 0.0, "axis {k}: {faulted}");
    }
    every_axis_stops_with(&csv, 3, "drive-fault", "knee_r's drive faults");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
