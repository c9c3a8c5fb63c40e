//! `sead --config FILE --check`: a good file passes, a bad one stops start-up with the key, the value, the
//! problem and the line, and a non-zero exit.

use std::process::Command;

use sead_test_support::process::{bin, sead_check, temp_dir, with_socket};

fn check(text: &str, name: &str) -> (bool, String) {
    let (ok, _, err) = check_output(text, name);
    (ok, err)
}

/// Exit success, stdout, stderr of `sead --check` on `text`.
fn check_output(text: &str, name: &str) -> (bool, String, String) {
    sead_check(&format!("cli-{name}"), text)
}

/// config/vcan.toml with `n` axes and the collect deadline `deadline_us`.
fn vcan_axes(n: usize, deadline_us: u32) -> String {
    let mut text = include_str!("../config/vcan.toml").replace(
        "collect_deadline_us = 500",
        &format!("collect_deadline_us = {deadline_us}"),
    );
    for i in 1..=n {
        text.push_str(&format!(
            "\n[[axis]]\nname = \"j{i}\"\nnode_id = {i}\nsensor_frame_id = {}\n",
            0x120 + i
        ));
    }
    text
}

#[test]
fn the_can_bus_budget_takes_two_axes_at_1_mbit_and_refuses_three() {
    let (ok, out, err) = check_output(&vcan_axes(2, 620), "budget2");
    assert!(ok, "{out}{err}");
    assert!(
        out.contains("SYNC 55 + 2 × TPDO1 135 + sensor frames 270 = 595 bits"),
        "{out}"
    );
    assert!(out.contains("fits"), "{out}");
    let (ok, out, err) = check_output(&vcan_axes(2, 400), "budget2early");
    assert!(!ok && out.contains("between 595 and 681"), "{out}{err}");
    assert!(err.contains("do not fit on the CAN bus"), "{err}");
    let (ok, out, err) = check_output(&vcan_axes(3, 900), "budget3");
    assert!(!ok, "{out}");
    assert!(
        out.contains("bus vcan0 at 1000000 bit/s")
            && out.contains("another bus")
            && out.contains("EtherCAT"),
        "{out}"
    );
    assert!(err.contains("do not fit"), "{err}");
}

const SIM: &str = include_str!("../config/sim.toml");

#[test]
fn shipped_configs_pass() {
    for (name, text) in [
        ("sim", SIM),
        ("vcan", include_str!("../config/vcan.toml")),
        ("hw", include_str!("../config/sead.toml")),
        ("exo-sim", include_str!("../config/exo-sim.toml")),
        ("exo-vcan", include_str!("../config/exo-vcan.toml")),
        ("exo-2bus", include_str!("../config/exo-2bus.toml")),
    ] {
        let (ok, err) = check(text, name);
        assert!(ok, "{name}: {err}");
    }
}

#[test]
fn a_bad_value_stops_start_up_naming_key_value_line() {
    let text = SIM.replace("torque_nm = 0.15", "torque_nm = -2.0");
    let line = text
        .lines()
        .position(|l| l.starts_with("torque_nm"))
        .expect("line")
        + 1;
    let (ok, err) = check(&text, "value");
    assert!(!ok);
    assert!(
        err.contains(&format!(
            "line {line}: limits.torque_nm = -2: must be a finite number greater than 0"
        )),
        "{err}"
    );
}

#[test]
fn an_unknown_key_stops_start_up() {
    let (ok, err) = check(
        &SIM.replace("[limits]\n", "[limits]\nforce_limit = 3\n"),
        "key",
    );
    assert!(!ok);
    assert!(err.contains("unknown field `force_limit`"), "{err}");
}

/// The daemon itself refuses what `sead --check` refuses: before the instance lock, the bus or the socket
/// (the interface named does not exist: had sead opened it, the error would be the bus's), with the bus and
/// the suggestion in the error, and a non-zero exit.
#[test]
fn the_daemon_refuses_a_configuration_over_the_bus_budget_before_opening_anything() {
    let dir = temp_dir("cli-overbudget");
    let sock = dir.join("sead.sock");
    let text =
        with_socket(&vcan_axes(2, 400), &sock).replace("iface = \"vcan0\"", "iface = \"nocan9\"");
    assert!(
        text.contains(&sock.display().to_string()),
        "socket path replaced"
    );
    let path = dir.join("sead.toml");
    std::fs::write(&path, &text).expect("write");
    let out = Command::new(bin("sead"))
        .arg("--config")
        .arg(&path)
        .env_remove("RUST_BACKTRACE")
        .output()
        .expect("run sead");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("bus nocan9: the cyclic frames do not fit")
            && err.contains("between 595 and 681")
            && err.contains("EtherCAT"),
        "{err}"
    );
    assert!(!err.contains("No such device"), "the bus was opened: {err}");
    assert!(!sock.exists(), "no socket");
    assert!(!dir.join("sead.sock.lock").exists(), "no instance lock");
    // The same file with a deadline that fits gets past the budget (and fails on the missing interface).
    std::fs::write(
        &path,
        text.replace("collect_deadline_us = 400", "collect_deadline_us = 620"),
    )
    .expect("write");
    let out = Command::new(bin("sead"))
        .arg("--config")
        .arg(&path)
        .output()
        .expect("run sead");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && !err.contains("do not fit"),
        "{err}"
    );
    assert!(err.contains("nocan9"), "{err}");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
