//! The `sead` binary end to end on the embedded simulator: it starts, tracks, answers `seactl status
//! --json` with the documented fields, and SIGTERM stops it safely with exit status 0.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn sead_runs_answers_status_and_stops_safely_on_sigterm() {
    let dir = std::env::temp_dir().join(format!("sead-proc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let sock = dir.join("sead.sock");
    let cfg = dir.join("sim.toml");
    let text = include_str!("../config/sim.toml").replace(
        "path = \"/tmp/sead.sock\"",
        &format!("path = \"{}\"", sock.display()),
    );
    std::fs::write(&cfg, text).expect("config");
    let sead = Command::new(env!("CARGO_BIN_EXE_sead"))
        .arg("--config")
        .arg(&cfg)
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn sead");
    let status = || {
        Command::new(env!("CARGO_BIN_EXE_seactl"))
            .arg("--socket")
            .arg(&sock)
            .args(["status", "--json"])
            .output()
            .expect("seactl")
    };
    let t = Instant::now();
    let mut json = serde_json::Value::Null;
    while t.elapsed() < Duration::from_secs(30) {
        let out = status();
        if out.status.success() {
            json = serde_json::from_slice(&out.stdout).expect("status JSON");
            if json["state"] == "enabled" && json["cycles"].as_u64().is_some_and(|c| c > 1000) {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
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
    let sigterm = || {
        let pid = nix::unistd::Pid::from_raw(sead.id() as i32);
        nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).expect("SIGTERM");
    };
    sigterm();
    let out = sead.wait_with_output().expect("sead exit");
    let log = String::from_utf8_lossy(&out.stderr);
    assert_eq!(json["state"], "enabled", "{log}");
    for f in fields {
        assert!(!json[f].is_null(), "status lacks {f}: {json}");
    }
    for p in ["p50", "p99", "p999", "max"] {
        assert!(json["wake_latency_us"][p].is_number());
    }
    assert!(out.status.success(), "exit {:?}: {log}", out.status);
    assert!(log.contains("zero torque, drive disabled"), "{log}");
    assert!(!sock.exists(), "the socket file is removed");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
