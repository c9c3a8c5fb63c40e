//! The `sead` binary end to end on the embedded simulator: it starts, tracks, answers `seactl status
//! --json` with the documented fields, and SIGTERM stops it safely with exit status 0.

use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn sead_runs_answers_status_and_stops_safely_on_sigterm() {
    let dir = temp_dir("proc");
    let mut sead = Sead::on_config(&dir, "sim", include_str!("../config/sim.toml"));
    let sock = sead.sock.clone();
    let json = sead.wait_enabled();
    let fields = [
        "state",
        "mode",
        "cycles",
        "overruns",
        "wake_latency_us",
        "compute_us",
        "force_n",
        "reference_n",
    ];
    let (exit, log) = sead.stop();
    assert_eq!(json["state"], "enabled", "{log}");
    for f in fields {
        assert!(!json[f].is_null(), "status lacks {f}: {json}");
    }
    for p in ["p50", "p99", "p999", "max"] {
        assert!(json["wake_latency_us"][p].is_number());
    }
    assert!(exit.success(), "exit {exit:?}: {log}");
    assert!(log.contains("zero torque, drive disabled"), "{log}");
    assert!(!sock.exists(), "the socket file is removed");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

use std::os::unix::fs::MetadataExt;
use std::path::Path;

use sead_test_support::failsafe::sim_settings;
use sead_test_support::process::{ReachableCopy, Sead, bin, request, temp_dir};

fn spawn_sead(cfg: &Path, sock: &Path, log: &Path, envs: &[(&str, &Path)]) -> Sead {
    Sead::spawn_with(cfg, sock, log, |c| {
        for (k, v) in envs {
            c.env(k, v);
        }
    })
}

/// SIGTERM: a safe stop and exit 0; its log.
fn stop(sead: Sead) -> String {
    let (st, text) = sead.stop();
    assert!(st.success(), "exit {st:?}: {text}");
    assert!(text.contains("zero torque, drive disabled"), "{text}");
    text
}

#[test]
fn a_second_sead_on_the_same_config_refuses_and_touches_nothing_of_the_first() {
    let dir = temp_dir("second");
    let (s, cfg) = sim_settings(&dir);
    let sock = s.socket.path.clone();
    let mut first = spawn_sead(&cfg, &sock, &dir.join("first.log"), &[]);
    first.wait_enabled();
    let inode = std::fs::metadata(&sock).expect("socket").ino();
    let before = first.status().expect("status");

    // It refuses: it exits by itself (bounded wait).
    let second = spawn_sead(&cfg, &sock, &dir.join("second.log"), &[]);
    let (exit, text) = second.wait_exit();
    println!("second sead: {exit:?}: {text}");
    assert!(!exit.success(), "{text}");
    assert!(
        text.contains(&format!("another sead (PID {})", first.id())),
        "names the holder: {text}"
    );
    assert!(
        text.contains("refusing to start") && text.contains(&sock.display().to_string()),
        "{text}"
    );
    // The first one's socket is the same file, and it still answers: enabled, cycles going on.
    assert_eq!(std::fs::metadata(&sock).expect("socket").ino(), inode);
    let after = first.status().expect("the first still answers");
    assert_eq!(after["state"], "enabled", "{after}");
    assert_eq!(after["fault"], serde_json::Value::Null, "{after}");
    assert!(after["cycles"].as_u64() > before["cycles"].as_u64());
    stop(first);
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

#[test]
fn a_stalled_recording_drops_rows_while_the_loop_telemetry_and_watchdog_go_on() {
    use std::io::BufRead;
    use std::os::unix::fs::OpenOptionsExt;
    use std::os::unix::net::UnixDatagram;

    let dir = temp_dir("stall");
    let (s, cfg) = sim_settings(&dir);
    let sock = s.socket.path.clone();
    let notify_path = dir.join("notify.sock");
    let notify = UnixDatagram::bind(&notify_path).expect("notify socket");
    notify
        .set_read_timeout(Some(Duration::from_millis(50)))
        .expect("timeout");
    let log = dir.join("sead.log");
    let mut sead = spawn_sead(&cfg, &sock, &log, &[("NOTIFY_SOCKET", &notify_path)]);
    sead.wait_enabled();

    // The "disk": a FIFO whose reader never reads (a 4 KiB pipe, full after a few dozen rows).
    let fifo = dir.join("stall.csv");
    nix::unistd::mkfifo(&fifo, nix::sys::stat::Mode::from_bits_truncate(0o600)).expect("mkfifo");
    let reader = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(&fifo)
        .expect("reader");
    // SAFETY: F_SETPIPE_SZ on a pipe this test owns; no memory is passed.
    unsafe {
        libc::fcntl(
            std::os::fd::AsRawFd::as_raw_fd(&reader),
            libc::F_SETPIPE_SZ,
            4096,
        )
    };
    let r = request(
        &sock,
        &format!(r#"{{"cmd":"record","path":"{}"}}"#, fifo.display()),
    )
    .expect("reply");
    assert_eq!(r["ok"], true, "{r}");

    // A subscriber on the socket, counting its lines.
    let lines = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let counted = lines.clone();
    let sub_sock = sock.clone();
    std::thread::spawn(move || {
        let mut s = std::os::unix::net::UnixStream::connect(&sub_sock).expect("connect");
        use std::io::Write;
        writeln!(s, r#"{{"cmd":"subscribe","decimation":10}}"#).expect("subscribe");
        for _ in std::io::BufReader::new(s).lines().map_while(Result::ok) {
            counted.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    });

    // Wait for the recorder's queue to fill: rows start being dropped.
    let t = Instant::now();
    while !std::fs::read_to_string(&log)
        .unwrap_or_default()
        .contains("rows dropped so far")
    {
        assert!(t.elapsed() < Duration::from_secs(60), "no drops reported");
        std::thread::sleep(Duration::from_millis(100));
    }
    // From here on storage is stalled: over 1.5 s (more than WatchdogSec=1s of the shipped unit) the
    // loop runs, the watchdog is fed, the subscriber gets its telemetry, the loop drops none.
    let drain = Instant::now();
    while drain.elapsed() < Duration::from_millis(200) && notify.recv(&mut [0u8; 256]).is_ok() {}
    let st0 = sead.status().expect("status");
    let lines0 = lines.load(std::sync::atomic::Ordering::Relaxed);
    let window = Instant::now();
    let mut watchdogs = 0;
    let mut buf = [0u8; 256];
    while window.elapsed() < Duration::from_millis(1500) {
        if let Ok(n) = notify.recv(&mut buf)
            && String::from_utf8_lossy(&buf[..n]).contains("WATCHDOG=1")
        {
            watchdogs += 1;
        }
    }
    drop(notify);
    let st1 = sead.status().expect("status");
    let got = lines.load(std::sync::atomic::Ordering::Relaxed) - lines0;
    let cycles = st1["cycles"].as_u64().unwrap_or(0) - st0["cycles"].as_u64().unwrap_or(0);
    println!(
        "storage stalled: over 1.5 s the loop ran {cycles} cycles, WATCHDOG=1 sent {watchdogs} times, the \
         subscriber got {got} lines; loop telemetry dropped {}",
        st1["telemetry_dropped"]
    );
    assert!(cycles > 500, "the loop goes on: {st0} -> {st1}");
    assert!(watchdogs >= 10, "the watchdog is fed: {watchdogs}");
    assert!(got >= 50, "the subscriber is served: {got}");
    assert_eq!(
        st1["telemetry_dropped"], 0,
        "the loop lost no telemetry: {st1}"
    );
    assert_eq!(st1["state"], "enabled", "{st1}");

    // Stopping the stalled recording gives up after its bound and says what was lost.
    let t = Instant::now();
    let r = request(&sock, r#"{"cmd":"record-stop"}"#).expect("reply");
    println!(
        "record-stop on stalled storage after {:?}: {r}",
        t.elapsed()
    );
    let e = r["error"].as_str().unwrap_or_default();
    assert!(
        e.contains("storage stalled") && e.contains("rows dropped"),
        "{r}"
    );
    drop(reader);
    stop(sead);
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

#[test]
fn require_rt_refuses_to_run_without_fifo_mlockall_or_the_latency_request() {
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::process::CommandExt;
    let dir = temp_dir("require-rt");
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).expect("chmod");
    let (s, cfg) = sim_settings(&dir);
    // As root every setting may be granted: run as nobody, who gets none of them (no CAP_SYS_NICE, no
    // CAP_IPC_LOCK, /dev/cpu_dma_latency is root's 0600). Nobody runs a copy it can reach: the build's
    // own may lie under a folder of mode 0700 (a clone in root's home or in `mktemp -d`).
    let as_nobody = nix::unistd::geteuid().is_root();
    let copy = as_nobody.then(|| ReachableCopy::of(&bin("sead")));
    let mut c = Command::new(
        copy.as_ref()
            .map_or_else(|| bin("sead"), |c| c.path.clone()),
    );
    c.arg("--config").arg(&cfg).arg("--require-rt");
    if as_nobody {
        c.uid(65534).gid(65534);
    }
    let out = c.output().expect("sead");
    drop(copy);
    let log = String::from_utf8_lossy(&out.stderr);
    println!("{log}");
    assert!(!out.status.success(), "{log}");
    assert!(log.contains("--require-rt"), "{log}");
    for refused in ["SCHED_FIFO", "mlockall", "cpu_dma_latency"] {
        assert!(log.contains(refused), "{refused} not named: {log}");
    }
    assert!(!s.socket.path.exists(), "the socket is removed again");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
