//! Exact replay of the `sead` binary's recording with six axes (`config/exo-sim.toml` on the embedded
//! simulator), driven by `seactl` only: recording started mid-run, then a per-axis gain change, a
//! per-axis mode change, setpoints on two axes, a SIGHUP gain reload (a `Gains` command per axis from the
//! daemon itself), the disable line and an enable. `sea-sim replay` reproduces every cycle of every axis.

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

fn ok(sock: &Path, args: &[&str]) {
    let out = seactl(sock, args);
    assert!(
        out.status.success(),
        "seactl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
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
fn six_axes_recorded_mid_run_by_the_sead_binary_replay_exactly() {
    let dir = std::env::temp_dir().join(format!("sead-replay-exo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let sock = dir.join("sead.sock");
    let cfg = dir.join("exo-sim.toml");
    let text = include_str!("../config/exo-sim.toml").replace(
        "path = \"/tmp/sead-exo.sock\"",
        &format!("path = \"{}\"", sock.display()),
    );
    std::fs::write(&cfg, &text).expect("config");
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
    loop {
        assert!(t.elapsed() < Duration::from_secs(60), "not enabled");
        assert!(sead.try_wait().expect("wait").is_none(), "sead exited");
        if let Some(s) = status(&sock)
            && s["axes"]
                .as_array()
                .is_some_and(|a| a.len() == 6 && a.iter().all(|x| x["state"] == "enabled"))
            && s["cycles"].as_u64().is_some_and(|c| c > 1500)
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let file = dir.join("exo.mcap");
    let _ = std::fs::remove_file(&file);
    ok(&sock, &["record", file.to_str().expect("path")]);
    std::thread::sleep(Duration::from_millis(300));
    ok(&sock, &["--axis", "knee_l", "gains", "--wc", "14"]);
    std::thread::sleep(Duration::from_millis(200));
    ok(&sock, &["--axis", "hip_r", "mode", "zero-force"]);
    ok(&sock, &["setpoints", "hip_l=3", "ankle_r=-4"]);
    std::thread::sleep(Duration::from_millis(200));
    // SIGHUP: the daemon reloads the gains of every axis from the file (a changed wc).
    std::fs::write(&cfg, text.replacen("wc = 10.0", "wc = 12.0", 1)).expect("config");
    let pid = nix::unistd::Pid::from_raw(sead.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGHUP).expect("SIGHUP");
    std::thread::sleep(Duration::from_millis(300));
    ok(&sock, &["disable"]);
    std::thread::sleep(Duration::from_millis(100));
    ok(&sock, &["enable"]);
    std::thread::sleep(Duration::from_millis(400));
    ok(&sock, &["record", "stop"]);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).expect("SIGTERM");
    let st = sead.wait().expect("exit");
    daemon.0 = None;
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    assert!(st.success(), "{log}");
    assert!(
        log.contains("gains reloaded"),
        "the SIGHUP reload ran: {log}"
    );

    let out = Command::new(env!("CARGO_BIN_EXE_sea-sim"))
        .arg("replay")
        .arg(&file)
        .output()
        .expect("sea-sim");
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{report}");
    assert!(out.status.success(), "{report}");
    assert!(report.contains("mismatched cycles: 0"), "{report}");
    assert!(!report.contains("stopped early"), "{report}");
    let compared: u64 = report
        .lines()
        .find_map(|l| l.strip_prefix("cycles compared: "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("a count");
    assert!(compared > 1200, "{report}");

    // What the file holds: six axes' inputs, the applied commands of all of the above.
    let bytes = std::fs::read(&file).expect("read");
    let rec = sead::service::replay::read_recording(&bytes).expect("recording");
    assert_eq!(rec.snapshot.axes, 6);
    assert!(
        rec.cycles
            .values()
            .all(|c| c[..6].iter().all(Option::is_some))
    );
    let kinds: Vec<String> = rec
        .applied
        .values()
        .map(|a| format!("{:?}", a.envelope.command))
        .collect();
    for want in ["Retune", "Mode", "Setpoints", "Gains", "Enable"] {
        assert!(
            kinds.iter().any(|k| k.starts_with(want)),
            "{want} in {kinds:?}"
        );
    }
    assert!(
        rec.cycles
            .values()
            .any(|c| c[0].is_some_and(|r| r.inputs.disable_taken.is_some())),
        "the disable line is in the inputs"
    );
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
