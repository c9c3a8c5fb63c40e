//! `sea-sim ethercat` rejects bad arguments and a missing interface with an error, not a panic, before
//! it needs CAP_NET_RAW.

use sead_test_support::process::sea_sim;

fn run(args: &[&str]) -> (Option<i32>, String) {
    sea_sim(&[&["ethercat"][..], args].concat())
}

#[test]
fn bad_times_are_errors_naming_the_flag() {
    for flag in [
        "--duration-s",
        "--drop-out-of-op-at-s",
        "--lose-frames-at-s",
        "--freeze-inputs-at-s",
    ] {
        for bad in ["1e300", "-1", "NaN", "inf"] {
            let (code, stderr) = run(&["--iface", "sead-none0", &format!("{flag}={bad}")]);
            // anyhow's error exit is 1; a panic would be 101.
            assert_eq!(code, Some(1), "{flag} {bad}: {stderr}");
            assert!(stderr.contains(flag), "{flag} {bad}: {stderr}");
        }
    }
    let (code, stderr) = run(&["--iface", "sead-none0", "--duration-s=0"]);
    assert_eq!(code, Some(1), "{stderr}");
}

#[test]
fn a_missing_interface_is_an_error() {
    let (code, stderr) = run(&["--iface", "sead-none0", "--duration-s=0.1"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("sead-none0"), "{stderr}");
    let (code, stderr) = run(&["--iface", "sead-none0", "--alias=5"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("--alias"), "{stderr}");
    let (code, _) = run(&[]);
    assert_eq!(code, Some(2), "clap: --iface is required");
}

#[test]
fn config_errors_name_the_file() {
    let (code, stderr) = run(&[
        "--iface",
        "sead-none0",
        "--config",
        "/nonexistent/sea-sim.toml",
    ]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("/nonexistent/sea-sim.toml"), "{stderr}");
    // The shipped example parses; then the missing interface is the error.
    let example = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sea-sim.toml");
    let (code, stderr) = run(&["--iface", "sead-none0", "--config", example]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("no interface 'sead-none0'"), "{stderr}");
}

#[test]
fn axes_and_per_axis_faults_are_checked() {
    for (args, want) in [
        (&["--axes", "0"][..], "--axes 0: must be 1 to 8"),
        (&["--axes", "9"][..], "--axes 9: must be 1 to 8"),
        (&["--axes", "2", "--usr1-axis", "3"][..], "--usr1-axis 3"),
        (
            &["--axes", "2", "--leave-op", "axis = 3, at_s = 1.0"][..],
            "--leave-op: axis = 3: must be 1 to 2",
        ),
        (&["--leave-op", "at_s = -1"][..], "--leave-op at_s"),
        (&["--leave-op", "when = 1"][..], "--leave-op 'when = 1'"),
        (
            &["--axes", "6", "--drive-fault", "axis = 7, at_s = 1.0"][..],
            "axis = 7: must be 1 to 6",
        ),
        (
            &[
                "--axes",
                "2",
                "--drive-fault",
                "axis = 2, at_s = 1.0, cod = 1",
            ][..],
            "--drive-fault",
        ),
        (
            &["--axes", "2", "--alias", "5", "--demo"][..],
            "--alias is for one",
        ),
    ] {
        let mut all = vec!["--iface", "sead-none0"];
        all.extend_from_slice(args);
        let (code, stderr) = run(&all);
        assert_eq!(code, Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(want), "{args:?}: {stderr}");
    }
    // Valid: six axes with a fault on the third get as far as the (missing) interface.
    let (code, stderr) = run(&[
        "--iface",
        "sead-none0",
        "--axes",
        "6",
        "--leave-op",
        "axis = 3, at_s = 2.0",
        "--drive-fault",
        "axis = 3, at_s = 6.0, code = 0x2310",
    ]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("sead-none0"), "{stderr}");
}
