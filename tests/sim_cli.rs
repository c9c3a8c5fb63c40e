//! `sea-sim run` rejects bad arguments with an error before it opens a socket (so this runs without vcan).

use sead_test_support::process::sea_sim;

fn run(args: &[&str]) -> (Option<i32>, String) {
    sea_sim(&[&["run", "--iface", "sead-none0"][..], args].concat())
}

#[test]
fn bad_durations_are_errors_not_panics() {
    for bad in ["1e300", "-1", "0", "NaN", "inf"] {
        let (code, stderr) = run(&[&format!("--duration-s={bad}")]);
        // anyhow's error exit is 1; a panic would be 101.
        assert_eq!(code, Some(1), "--duration-s {bad}: {stderr}");
        assert!(
            stderr.contains("--duration-s"),
            "--duration-s {bad}: {stderr}"
        );
    }
}

#[test]
fn bad_fault_flags_name_the_flag() {
    let (code, stderr) = run(&["--drop-sensor", "from_s = 1.0, every = 0"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("every"), "{stderr}");
    let (code, stderr) = run(&["--heartbeat-loss", "from_s = "]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("--heartbeat-loss"), "{stderr}");
}

#[test]
fn bad_lifecycle_fault_flags_are_clear_errors() {
    let cases: [(&[&str], &str); 6] = [
        (
            &["--sto", "from_s = 2.0, to_s = 1.0"],
            "sto: the window ends before it starts",
        ),
        (&["--drive-reboot", "at = 1.0"], "--drive-reboot"),
        (
            &["--sensor-reboot", "at_s = 1.0, down_s = 100.0"],
            "sensor_reboot.down_s",
        ),
        (
            &["--bus-off", "from_s = -1.0"],
            "bus_off: times must be finite",
        ),
        (&["--tpdo-stop", "from_s = 1.0, every = 2"], "--tpdo-stop"),
        (&["--sensor-frame-id", "0x181"], "sensor_frame_id 0x181"),
    ];
    for (args, want) in cases {
        let (code, stderr) = run(args);
        assert_eq!(code, Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(want), "{args:?}: want {want:?} in {stderr}");
    }
}

#[test]
fn bad_axis_counts_and_fault_axes_are_errors_naming_them() {
    let (code, stderr) = run(&["--axes", "9"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("--axes 9: must be 1 to 8"), "{stderr}");
    let (code, stderr) = run(&["--axes", "2", "--drop-sensor", "axis = 3, from_s = 1.0"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("--drop-sensor") && stderr.contains("axis = 3: must be 1 to 2"),
        "{stderr}"
    );
    let (code, stderr) = run(&["--axes", "2", "--node-id", "127"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("node ids beyond 127"), "{stderr}");
}

/// `sea-sim run --config` with `[[axis]]` tables: a flag that contradicts them, or tables that collide, is an
/// error naming the problem before any socket opens.
#[test]
fn axis_tables_in_the_config_file_and_flags_that_contradict_them() {
    let dir = std::env::temp_dir().join(format!("sea-sim-axes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let file = dir.join("sim.toml");
    std::fs::write(&file, include_str!("../config/sea-sim-exo-vcan.toml")).expect("write");
    let path = file.to_str().expect("utf-8 path");
    let (code, stderr) = run(&["--config", path, "--axes", "3"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("lists 2 [[axis]] tables"), "{stderr}");
    let (code, stderr) = run(&["--config", path, "--node-id", "5"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("give every axis' address"), "{stderr}");
    let (code, stderr) = run(&["--config", path, "--drop-sensor", "axis = 3, from_s = 1.0"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("axis = 3: must be 1 to 2"), "{stderr}");
    // Past the axes: the only error left is the missing interface.
    let (code, stderr) = run(&["--config", path, "--drop-sensor", "axis = 2, from_s = 1.0"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        !stderr.contains("axis") && stderr.contains("sead-none0"),
        "{stderr}"
    );
    std::fs::write(
        &file,
        include_str!("../config/sea-sim-exo-vcan.toml").replace("node_id = 2", "node_id = 1"),
    )
    .expect("write");
    let (code, stderr) = run(&["--config", path]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("node_id 1 is axis number 1's too"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
