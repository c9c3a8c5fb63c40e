//! No client can starve a disable: every client slot held (one by a lease holder that is stopped with
//! SIGSTOP) plus 2000 more idle connections; `seactl disable` is answered within 100 ms and takes effect,
//! the stopped holder's lease expires into its fallback, threads and locked memory stay bounded. The
//! process locks its memory (mlockall, as sead does) so that locked memory is what sead's would be.
//! Alone in its own test binary: the thread and memory counts are the process's.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use sead::service::config::{OverrunPolicy, Settings};
use sead::service::protocol::{Reply, Status};
use sead_test_support::inproc::{Daemon, Options};
use sead_test_support::process::{bin, temp_dir};

const IDLE_CONNECTIONS: usize = 2000;

/// `Threads`, `VmLck` and `VmRSS` (kB) of this process.
fn threads_and_locked_kb() -> (u64, u64, u64) {
    let text = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{name} in /proc/self/status"))
    };
    (field("Threads:"), field("VmLck:"), field("VmRSS:"))
}

/// `status` on a fresh connection (beyond the slots this is the overflow path).
fn status(path: &Path) -> Status {
    let mut s = UnixStream::connect(path).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(5))).ok();
    writeln!(s, r#"{{"cmd":"status"}}"#).expect("write");
    let mut line = String::new();
    BufReader::new(s).read_line(&mut line).expect("read");
    let r: Reply = serde_json::from_str(&line).expect("json");
    r.status.unwrap_or_else(|| panic!("status reply: {line}"))
}

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn a_disable_gets_through_a_full_house_and_a_stopped_lease_holder_expires() {
    // Locked memory as under sead (which runs its loop after mlockall(MCL_CURRENT | MCL_FUTURE)).
    let locked = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).is_ok();
    let mut s = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
    let dir = temp_dir("flood");
    let path = dir.join("sead.sock");
    s.socket.path = path.clone();
    assert_eq!(s.socket.max_clients, 16, "the default");
    // This test judges the socket, not the schedule: on a loaded machine the (non-real-time) loop thread
    // may miss periods, which must not fault it here.
    s.cycle.overrun = OverrunPolicy::Skip {
        fault_after: 1_000_000,
    };
    s.first_mut().sensor.checks.stale_cycles = 1000;

    let daemon = Daemon::start(s.clone(), Options::default());
    daemon.serve(&path);
    wait_for("the loop to enable", Duration::from_secs(20), || {
        let st = status(&path);
        st.state == "enabled" && st.cycles > 500
    });
    let (threads_idle, locked_idle, rss_idle) = threads_and_locked_kb();

    // Slot 1: a lease holder streaming a setpoint, then stopped.
    let seactl = bin("seactl");
    let mut holder = Command::new(&seactl)
        .args(["--socket", path.to_str().expect("utf-8")])
        .args(["force", "10", "--lease-ms", "200"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("seactl force");
    let holder_pid = holder.id();
    wait_for("the lease to be held", Duration::from_secs(20), || {
        let l = status(&path).lease;
        l.state == "held" && l.holder_pid == Some(holder_pid)
    });
    kill(Pid::from_raw(holder_pid as i32), Signal::SIGSTOP).expect("SIGSTOP");
    let stopped_at = status(&path).time_s;

    // Slots 2..16: idle clients.
    let mut idle: Vec<UnixStream> = (1..s.socket.max_clients)
        .map(|_| UnixStream::connect(&path).expect("connect"))
        .collect();
    wait_for("every slot taken", Duration::from_secs(20), || {
        daemon.shared.clients() == s.socket.max_clients
    });
    // 2000 more, all idle.
    let flood_start = Instant::now();
    for _ in 0..IDLE_CONNECTIONS {
        idle.push(UnixStream::connect(&path).expect("connect"));
    }
    println!(
        "{} idle connections opened in {:.0} ms",
        IDLE_CONNECTIONS,
        flood_start.elapsed().as_secs_f64() * 1e3
    );
    let (threads_full, locked_full, rss_full) = threads_and_locked_kb();
    println!(
        "threads {threads_idle} -> {threads_full}, VmLck {locked_idle} kB -> {locked_full} kB, VmRSS {rss_idle} kB -> {rss_full} kB (mlockall {})",
        if locked { "on" } else { "refused" }
    );
    assert!(
        threads_full <= threads_idle + s.socket.max_clients as u64 + 2,
        "threads bounded: {threads_idle} -> {threads_full}"
    );
    if locked {
        assert!(
            locked_full <= locked_idle + 16 * 1024,
            "locked memory bounded: {locked_idle} kB -> {locked_full} kB"
        );
    }
    assert_eq!(daemon.shared.clients(), s.socket.max_clients);

    // The stopped holder sends nothing: its lease expires into zero force on the loop's clock.
    let mut expired = None;
    wait_for("the lease to expire", Duration::from_secs(20), || {
        let st = status(&path);
        let done = st.lease.expired;
        if done {
            expired = Some(st);
        }
        done
    });
    let st = expired.expect("expired");
    println!(
        "lease expired ({}) within {:.0} ms of loop time after SIGSTOP: state {}, mode {}, lease {:?}",
        st.lease.reason.as_deref().unwrap_or("?"),
        (st.time_s - stopped_at) * 1e3,
        st.state,
        st.mode,
        st.lease
    );
    assert_eq!(st.lease.reason.as_deref(), Some("timeout"));
    assert_eq!(st.lease.holder_pid, Some(holder_pid));
    assert_eq!(
        (st.state.as_str(), st.mode.as_str()),
        ("enabled", "zero-force")
    );

    // A busy reply for anything else beyond the slots.
    let mut extra = UnixStream::connect(&path).expect("connect");
    writeln!(extra, r#"{{"cmd":"setpoint","force_n":5}}"#).expect("write");
    let mut line = String::new();
    BufReader::new(extra).read_line(&mut line).expect("read");
    let r: Reply = serde_json::from_str(&line).expect("json");
    assert!(
        !r.ok && r.error.as_deref().is_some_and(|e| e.starts_with("busy")),
        "{line}"
    );

    // seactl disable through the full house.
    let t0 = Instant::now();
    let out = Command::new(&seactl)
        .args(["--socket", path.to_str().expect("utf-8"), "disable"])
        .output()
        .expect("seactl disable");
    let latency = t0.elapsed();
    println!(
        "seactl disable answered in {:.1} ms (process start included): {}",
        latency.as_secs_f64() * 1e3,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{out:?}");
    assert!(latency < Duration::from_millis(100), "{latency:?}");
    let st = status(&path);
    assert_eq!(st.state, "disabled");
    assert!(st.command_nm == 0.0, "zero torque: {}", st.command_nm);

    kill(Pid::from_raw(holder_pid as i32), Signal::SIGKILL).ok();
    kill(Pid::from_raw(holder_pid as i32), Signal::SIGCONT).ok();
    holder.wait().ok();
    drop(idle);
    let report = daemon.stop();
    assert!(report.stopped_safely);
    std::fs::remove_dir_all(&dir).ok();
}
