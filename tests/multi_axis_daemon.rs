//! The `sead` binary with six axes (`config/exo-sim.toml` on the embedded simulator): all six enabled at
//! 1000 cycles/s ± 1 %, `seactl status --json` with an `axes` array, `seactl --axis` addressing one axis,
//! `seactl setpoints` several, `seactl status` printing every axis, SIGTERM stopping all with exit 0.

use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn seactl(sock: &Path, args: &[&str]) -> Output {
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

/// The daemon, killed if the test fails before it stops it.
struct Daemon(Option<std::process::Child>);

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn six_axes_run_at_1_khz_and_answer_per_axis() {
    let dir = std::env::temp_dir().join(format!("sead-exo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let sock = dir.join("sead.sock");
    let cfg = dir.join("exo-sim.toml");
    let text = include_str!("../config/exo-sim.toml").replace(
        "path = \"/tmp/sead-exo.sock\"",
        &format!("path = \"{}\"", sock.display()),
    );
    std::fs::write(&cfg, text).expect("config");
    let log_path = dir.join("sead.log");
    let mut daemon = Daemon(Some(
        Command::new(env!("CARGO_BIN_EXE_sead"))
            .arg("--config")
            .arg(&cfg)
            .env_remove("NOTIFY_SOCKET")
            .stderr(std::fs::File::create(&log_path).expect("log"))
            .spawn()
            .expect("spawn sead"),
    ));
    let sead = daemon.0.as_mut().expect("child");
    let t = Instant::now();
    let mut first = serde_json::Value::Null;
    while t.elapsed() < Duration::from_secs(60) {
        assert!(sead.try_wait().expect("wait").is_none(), "sead exited");
        if let Some(s) = status(&sock)
            && s["axes"]
                .as_array()
                .is_some_and(|a| a.len() == 6 && a.iter().all(|x| x["state"] == "enabled"))
            && s["cycles"].as_u64().is_some_and(|c| c > 1000)
        {
            first = s;
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(first["axes"].as_array().map(Vec::len), Some(6), "{first}");
    std::thread::sleep(Duration::from_secs(3));
    let later = status(&sock).expect("status");
    let cycles = later["cycles"].as_u64().unwrap_or(0) - first["cycles"].as_u64().unwrap_or(0);
    let secs = later["time_s"].as_f64().unwrap_or(0.0) - first["time_s"].as_f64().unwrap_or(0.0);
    let rate = cycles as f64 / secs;
    println!(
        "six axes: {rate:.1} cycles/s of loop time; compute p99 {} µs; overruns {}",
        later["compute_us"]["p99"], later["overruns"]
    );
    assert!((rate - 1000.0).abs() <= 10.0, "{rate} cycles/s");
    // The top level stays axis 0's.
    assert_eq!(later["state"], later["axes"][0]["state"]);
    assert_eq!(later["axes"][3]["name"], "knee_r");
    // Every axis its own command smoothness (enabled for more than a second by now); the top level axis 0's.
    for i in 0..6 {
        let tv = later["axes"][i]["cmd_tv_nm_per_s"].as_f64();
        assert!(tv.is_some_and(|v| v > 0.0), "axis {i}: {later}");
        assert!(
            later["axes"][i]["at_limit_pct"].as_f64().is_some(),
            "{later}"
        );
    }
    assert_eq!(
        later["cmd_tv_nm_per_s"],
        later["axes"][0]["cmd_tv_nm_per_s"]
    );

    // One axis by name; an ambiguous one is refused naming the axes.
    let out = seactl(&sock, &["force", "7"]);
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("add \"axis\"") && e.contains("knee_l"), "{e}");
    let out = seactl(&sock, &["--axis", "knee_l", "force", "7"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = seactl(&sock, &["setpoints", "hip_l=3", "ankle_r=-4"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::thread::sleep(Duration::from_millis(500));
    let s = status(&sock).expect("status");
    let reference = |i: usize| s["axes"][i]["reference_n"].as_f64().unwrap_or(f64::NAN);
    // The prefilter has (nearly) reached each new setpoint; the others still track the sine.
    assert!((reference(2) - 7.0).abs() < 0.05, "{s}");
    assert!((reference(0) - 3.0).abs() < 0.05, "{s}");
    assert!((reference(5) + 4.0).abs() < 0.05, "{s}");
    let out = seactl(&sock, &["status"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for name in ["hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r"] {
        assert!(text.contains(name), "{text}");
    }
    // The law and gains each axis runs (config/exo-sim.toml's [controller]), axis 0's on top.
    assert!(
        text.contains("law        eeso-mffc  wc 10 wo 200 alpha0 1000000"),
        "{text}"
    );
    assert_eq!(
        text.matches("law eeso-mffc  wc 10 wo 200 alpha0 1000000")
            .count(),
        6,
        "{text}"
    );

    let pid = nix::unistd::Pid::from_raw(sead.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).expect("SIGTERM");
    let status = sead.wait().expect("sead exit");
    daemon.0 = None;
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    assert!(status.success(), "exit {status:?}: {log}");
    assert!(log.contains("zero torque, drive disabled"), "{log}");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
