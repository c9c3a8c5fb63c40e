//! Exact replay of the `sead` binary's recordings on the embedded simulator, driven by `seactl` only:
//! - six axes (`config/exo-sim.toml`): recording started mid-run, then a per-axis gain change, a per-axis
//!   mode change, setpoints on two axes, a SIGHUP gain reload (a `Gains` command per axis from the daemon
//!   itself), the disable line and an enable;
//! - one axis (`config/sim.toml` with its `[simulator]` example on: the sensor board silent for 10 ms at 8 s
//!   of simulated time): recording started mid-run, a gain change, two mode changes, the simulator's fault
//!   latched as `sensor-stale`, `seactl reset` and `seactl enable`.
//!
//! `sea-sim replay` reproduces every cycle of every axis.

use sead_test_support::process::{Sead, bin, config_in, temp_dir, with_socket};
use sead_test_support::replay as replay_support;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

fn cycles(s: &serde_json::Value) -> u64 {
    s["cycles"].as_u64().expect("cycles")
}

/// `config/sim.toml` with its commented `[simulator]` example switched on (everything from the line
/// `# [simulator]` on, uncommented).
fn sim_toml_with_its_fault_example() -> String {
    let sim = include_str!("../config/sim.toml");
    let at = sim
        .find("\n# [simulator]\n")
        .expect("the example in sim.toml")
        + 1;
    let example: String = sim[at..]
        .lines()
        .map(|l| format!("{}\n", l.strip_prefix("# ").unwrap_or(l)))
        .collect();
    format!("{}{example}", &sim[..at])
}

/// `sea-sim replay FILE`: it succeeds, every cycle identical, none left out; the cycles compared.
fn replay_exactly(file: &Path) -> (u64, String) {
    let (ok, report) = sead_test_support::process::sea_sim_replay(&[file]);
    println!("{report}");
    assert!(ok, "{report}");
    assert!(report.contains("mismatched cycles: 0"), "{report}");
    assert!(!report.contains("stopped early"), "{report}");
    let compared: u64 = report
        .lines()
        .find_map(|l| l.strip_prefix("cycles compared: "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("a count");
    (compared, report)
}

#[test]
fn six_axes_recorded_mid_run_by_the_sead_binary_replay_exactly() {
    let dir = temp_dir("replay-exo");
    let (cfg, sock) = config_in(&dir, "exo-sim", include_str!("../config/exo-sim.toml"));
    let text = std::fs::read_to_string(&cfg).expect("config");
    let mut sead = Sead::spawn(&cfg, &sock, &dir.join("sead.log"));
    sead.wait_for("six axes enabled past 1500 cycles", |s| {
        s["axes"]
            .as_array()
            .is_some_and(|a| a.len() == 6 && a.iter().all(|x| x["state"] == "enabled"))
            && s["cycles"].as_u64().is_some_and(|c| c > 1500)
    });
    let file = dir.join("exo.mcap");
    let _ = std::fs::remove_file(&file);
    sead.seactl_ok(&["record", file.to_str().expect("path")]);
    std::thread::sleep(Duration::from_millis(300));
    sead.seactl_ok(&["--axis", "knee_l", "gains", "--wc", "14"]);
    std::thread::sleep(Duration::from_millis(200));
    sead.seactl_ok(&["--axis", "hip_r", "mode", "zero-force"]);
    sead.seactl_ok(&["setpoints", "hip_l=3", "ankle_r=-4"]);
    std::thread::sleep(Duration::from_millis(200));
    // SIGHUP: the daemon reloads the gains of every axis from the file (a changed wc).
    std::fs::write(&cfg, text.replacen("wc = 10.0", "wc = 12.0", 1)).expect("config");
    sead.signal(nix::sys::signal::Signal::SIGHUP);
    std::thread::sleep(Duration::from_millis(300));
    sead.seactl_ok(&["disable"]);
    std::thread::sleep(Duration::from_millis(100));
    sead.seactl_ok(&["enable"]);
    std::thread::sleep(Duration::from_millis(400));
    sead.seactl_ok(&["record", "stop"]);
    let (st, log) = sead.stop();
    assert!(st.success(), "{log}");
    assert!(
        log.contains("gains reloaded"),
        "the SIGHUP reload ran: {log}"
    );

    let (compared, report) = replay_exactly(&file);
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
    replay_support::assert_applied(&rec, &["Retune", "Mode", "Setpoints", "Gains", "Enable"]);
    assert!(
        rec.cycles
            .values()
            .any(|c| c[0].is_some_and(|r| r.inputs.disable_taken.is_some())),
        "the disable line is in the inputs"
    );
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

/// The simulator's sensor drop of `config/sim.toml`'s example, in simulated seconds (≈ cycles / 1000).
const DROP_FROM_S: f64 = 8.0;
const DROP_TO_S: f64 = 8.01;

#[test]
fn a_recording_with_a_simulator_fault_reset_and_enable_replays_exactly() {
    let dir = temp_dir("replay-fault");
    let sock = dir.join("sead.sock");
    let cfg = dir.join("sim.toml");
    let text = with_socket(&sim_toml_with_its_fault_example(), &sock)
        .replace("status_line = true", "status_line = false");
    assert!(
        text.contains(&format!(
            "drop_sensor = {{ from_s = {DROP_FROM_S:?}, to_s = {DROP_TO_S:?} }}"
        )),
        "the example's schedule is the one this test expects"
    );
    std::fs::write(&cfg, &text).expect("config");
    let check = Command::new(bin("sead"))
        .arg("--config")
        .arg(&cfg)
        .arg("--check")
        .output()
        .expect("sead --check");
    let check_out = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success(), "{check_out}");
    assert!(
        check_out.contains(
            "simulator faults on axis sea (simulated time, [simulator.faults]): drop_sensor"
        ),
        "{check_out}"
    );

    let mut sead = Sead::spawn(&cfg, &sock, &dir.join("sead.log"));
    // Recording from cycle ~1500 on: the drop (≈ cycle 8000) comes well after its first cycle.
    let up = sead.wait_for("enabled", |s| s["state"] == "enabled" && cycles(s) > 1500);
    println!("recording from about cycle {}", cycles(&up));
    let file = dir.join("fault.mcap");
    let _ = std::fs::remove_file(&file);
    sead.seactl_ok(&["record", file.to_str().expect("path")]);
    std::thread::sleep(Duration::from_millis(200));
    sead.seactl_ok(&["gains", "--wc", "14"]);
    std::thread::sleep(Duration::from_millis(200));
    sead.seactl_ok(&["mode", "zero-force"]);
    std::thread::sleep(Duration::from_millis(200));
    sead.seactl_ok(&["mode", "tracking"]);
    // The simulator's drop, seen by sead: latched until a reset.
    let faulted = sead.wait_for("the sensor-stale fault", |s| s["state"] == "fault");
    assert_eq!(faulted["fault"], "sensor-stale", "{faulted}");
    println!("fault seen at cycle {}", cycles(&faulted));
    // Reset once the window is over (simulated time: cycles, however slow the machine).
    let at = cycles(&faulted);
    sead.wait_for("the drop's window over", |s| cycles(s) > at + 200);
    sead.seactl_ok(&["reset"]);
    sead.wait_for("the fault cleared", |s| s["state"] == "disabled");
    sead.seactl_ok(&["enable"]);
    let enabled = sead.wait_for("enabled again", |s| s["state"] == "enabled");
    let at = cycles(&enabled);
    sead.wait_for("running after the enable", |s| cycles(s) > at + 300);
    sead.seactl_ok(&["record", "stop"]);
    let (st, log) = sead.stop();
    assert!(st.success(), "{log}");

    let (compared, report) = replay_exactly(&file);

    // What the file holds: mid-run start, the commands, the fault in the loop's states and telemetry.
    let bytes = std::fs::read(&file).expect("read");
    let rec = sead::service::replay::read_recording(&bytes).expect("recording");
    assert_eq!(compared as usize, rec.cycles.len(), "{report}");
    assert!(rec.snapshot.cycle > 1500, "{}", rec.snapshot.cycle);
    replay_support::assert_applied(&rec, &["Retune", "Mode", "Reset", "Enable"]);
    let states = replay_support::axis0_states(&rec);
    let stale = states
        .iter()
        .filter(|s| s.fault().map(|f| f.name()) == Some("sensor-stale"))
        .count();
    println!(
        "{stale} of {} recorded cycles in sensor-stale",
        states.len()
    );
    assert!(stale > 0, "a fault in the recording");
    assert_eq!(states.first().map(|s| s.name()), Some("enabled"));
    assert_eq!(states.last().map(|s| s.name()), Some("enabled"));
    let telemetry_faults = mcap::MessageStream::new(&bytes)
        .expect("stream")
        .map(|m| m.expect("message"))
        .filter(|m| m.channel.topic == "/sead/axis0/telemetry")
        .filter(|m| {
            serde_json::from_slice::<serde_json::Value>(&m.data).expect("json")["fault"]
                == "sensor-stale"
        })
        .count();
    assert_eq!(telemetry_faults, stale, "the telemetry names the fault");
    // The journal's lines (here on stderr; journald under systemd, the same `tracing` events) tell the
    // fault, its drive going off, and the recovery.
    for line in [
        "axis sea: fault sensor-stale: zero torque, mode tracking",
        "axis sea: fault sensor-stale (drive off), mode tracking",
        "axis sea: disabled, mode tracking",
        "axis sea: enabled, mode tracking",
    ] {
        assert!(log.contains(line), "journal line `{line}`: {log}");
    }
    assert!(
        log.lines()
            .any(|l| l.contains("WARN") && l.contains("fault sensor-stale: zero torque")),
        "a fault is a warning: {log}"
    );
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
