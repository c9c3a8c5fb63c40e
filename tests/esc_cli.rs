//! `sea-sim ethercat` rejects bad arguments and a missing interface with an error, not a panic, before
//! it needs CAP_NET_RAW.

use std::process::Command;

fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sea-sim"))
        .arg("ethercat")
        .args(args)
        .output()
        .expect("spawn sea-sim");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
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
