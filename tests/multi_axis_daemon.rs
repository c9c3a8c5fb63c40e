//! The `sead` binary with six axes (`config/exo-sim.toml` on the embedded simulator): all six enabled at
//! 1000 cycles/s ± 1 %, `seactl status --json` with an `axes` array, `seactl --axis` addressing one axis,
//! `seactl setpoints` several, `seactl status` printing every axis, SIGTERM stopping all with exit 0.

use std::time::Duration;

use sead_test_support::process::{Sead, temp_dir};

#[test]
fn six_axes_run_at_1_khz_and_answer_per_axis() {
    let dir = temp_dir("exo");
    let mut sead = Sead::on_config(&dir, "exo-sim", include_str!("../config/exo-sim.toml"));
    let first = sead.wait_for("six axes enabled past 1000 cycles", |s| {
        s["axes"]
            .as_array()
            .is_some_and(|a| a.len() == 6 && a.iter().all(|x| x["state"] == "enabled"))
            && s["cycles"].as_u64().is_some_and(|c| c > 1000)
    });
    assert_eq!(first["axes"].as_array().map(Vec::len), Some(6), "{first}");
    std::thread::sleep(Duration::from_secs(3));
    let later = sead.status().expect("status");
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
    let out = sead.seactl(&["force", "7"]);
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("add \"axis\"") && e.contains("knee_l"), "{e}");
    let out = sead.seactl(&["--axis", "knee_l", "force", "7"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = sead.seactl(&["setpoints", "hip_l=3", "ankle_r=-4"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::thread::sleep(Duration::from_millis(500));
    let s = sead.status().expect("status");
    let reference = |i: usize| s["axes"][i]["reference_n"].as_f64().unwrap_or(f64::NAN);
    // The prefilter has (nearly) reached each new setpoint; the others still track the sine.
    assert!((reference(2) - 7.0).abs() < 0.05, "{s}");
    assert!((reference(0) - 3.0).abs() < 0.05, "{s}");
    assert!((reference(5) + 4.0).abs() < 0.05, "{s}");
    let out = sead.seactl(&["status"]);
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

    let (status, log) = sead.stop();
    assert!(status.success(), "exit {status:?}: {log}");
    assert!(log.contains("zero torque, drive disabled"), "{log}");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
