use super::*;

const SIM: &str = include_str!("../../../config/sim.toml");

/// The sim config with one line replaced (`key = ...` inside `[table]`).
fn with(table: &str, key: &str, line: &str) -> String {
    let mut out = String::new();
    let mut current = String::new();
    for l in SIM.lines() {
        if l.starts_with('[') {
            current = l.trim_matches(|c| c == '[' || c == ']').to_string();
        }
        if current == table && l.split('=').next().map(str::trim) == Some(key) {
            out.push_str(line);
        } else {
            out.push_str(l);
        }
        out.push('\n');
    }
    assert!(out != SIM, "{table}.{key} not in sim.toml");
    out
}

fn error(text: &str) -> String {
    Settings::parse(text)
        .expect_err("config should be refused")
        .to_string()
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.starts_with(needle))
        .expect("needle")
        + 1
}

#[test]
fn shipped_files_are_valid() {
    let sim = Settings::parse(SIM).expect("sim.toml");
    assert_eq!(sim.bus, BusSettings::Sim { seed: 1 });
    assert_eq!(sim.cycle.period, Duration::from_millis(1));
    assert_eq!(sim.socket.path, PathBuf::from("/tmp/sead.sock"));
    let vcan = Settings::parse(include_str!("../../../config/vcan.toml")).expect("vcan.toml");
    assert_eq!(
        vcan.bus,
        BusSettings::SocketCan {
            iface: "vcan0".into()
        }
    );
    let hw = Settings::parse(include_str!("../../../config/sead.toml")).expect("sead.toml");
    assert_eq!(
        hw.bus,
        BusSettings::SocketCan {
            iface: "can0".into()
        }
    );
    assert_eq!(hw.socket.group.as_deref(), Some("sead"));
    assert_eq!(hw.reference, ReferenceSettings::ZeroForce);
}

#[test]
fn unknown_key_is_named_with_its_line() {
    let text = with("limits", "force_n", "forse_n = 150.0");
    let e = error(&text);
    assert!(e.contains("forse_n"), "{e}");
    assert!(
        e.starts_with(&format!("line {}:", line_of(&text, "forse_n"))),
        "{e}"
    );
}

#[test]
fn wrong_type_points_at_the_line() {
    let text = with("limits", "torque_nm", "torque_nm = \"lots\"");
    let e = error(&text);
    assert!(
        e.starts_with(&format!("line {}:", line_of(&text, "torque_nm"))),
        "{e}"
    );
    assert!(e.contains("string"), "{e}");
}

#[test]
fn missing_key_is_named() {
    let text = with("limits", "torque_nm", "");
    assert!(error(&text).contains("`torque_nm`"), "{}", error(&text));
}

#[test]
fn syntax_error_has_a_line() {
    let text = with("drive", "node_id", "node_id = = 1");
    let e = error(&text);
    assert!(
        e.starts_with(&format!("line {}:", line_of(&text, "node_id"))),
        "{e}"
    );
}

#[test]
fn out_of_range_integer_names_key_value_and_range() {
    let text = with("drive", "node_id", "node_id = 300");
    let e = error(&text);
    let line = line_of(&text, "node_id");
    assert_eq!(
        e,
        format!("line {line}: drive.node_id = 300: must be an integer from 1 to 127")
    );
    let e = error(&with("loop", "priority", "priority = 0"));
    assert!(
        e.contains("loop.priority = 0: must be an integer from 1 to 99"),
        "{e}"
    );
}

#[test]
fn non_positive_or_non_finite_floats_are_refused() {
    let e = error(&with("limits", "torque_nm", "torque_nm = -0.1"));
    assert!(
        e.contains("limits.torque_nm = -0.1: must be a finite number greater than 0"),
        "{e}"
    );
    let e = error(&with("controller", "wc", "wc = nan"));
    assert!(e.contains("controller.wc = NaN"), "{e}");
    let e = error(&with("actuator", "screw_lead_m", "screw_lead_m = inf"));
    assert!(e.contains("actuator.screw_lead_m = inf"), "{e}");
}

#[test]
fn unknown_choice_lists_the_choices() {
    let e = error(&with("controller", "kind", "kind = \"lqr\""));
    assert!(
        e.contains("controller.kind = lqr: must be one of \"eeso-mffc\""),
        "{e}"
    );
    let e = error(&with("loop", "overrun", "overrun = \"ignore\""));
    assert!(
        e.contains("loop.overrun = ignore: must be \"skip\" or \"fault\""),
        "{e}"
    );
    let e = error(&with("bus", "kind", "kind = \"profinet\""));
    assert!(e.contains("bus.kind = profinet"), "{e}");
    let e = error(&with("bus", "kind", "kind = \"ethercat\""));
    assert!(e.contains("the [ethercat] table is required"), "{e}");
}

#[test]
fn inconsistent_values_are_refused() {
    let e = error(&with(
        "limits",
        "setpoint_force_n",
        "setpoint_force_n = 200.0",
    ));
    assert!(
        e.contains("limits.setpoint_force_n = 200: must not exceed limits.force_n"),
        "{e}"
    );
    let e = error(&with("controller", "wo", "wo = 5.0"));
    assert!(
        e.contains("controller.wo = 5: the observer must be at least as fast"),
        "{e}"
    );
    let e = error(&with(
        "loop",
        "collect_deadline_us",
        "collect_deadline_us = 1000",
    ));
    assert!(
        e.contains("loop.collect_deadline_us = 1000: must be shorter than loop.period_us"),
        "{e}"
    );
    let e = error(&with("reference", "frequency_hz", "frequency_hz = 50.0"));
    assert!(
        e.contains("reference.frequency_hz = 50: the sine's peak rate"),
        "{e}"
    );
    let e = error(&with("reference", "amplitude_n", "amplitude_n = 500.0"));
    assert!(
        e.contains("reference.amplitude_n = 500: must be within"),
        "{e}"
    );
    let e = error(&with(
        "drive",
        "heartbeat_timeout_ms",
        "heartbeat_timeout_ms = 0.5",
    ));
    assert!(e.contains("must be at least one loop period"), "{e}");
}

#[test]
fn socketcan_needs_an_interface() {
    let e = error(&with("bus", "kind", "kind = \"socketcan\""));
    assert!(e.contains("bus.iface = (missing): is required"), "{e}");
}

#[test]
fn socket_path_must_be_absolute_and_short() {
    let e = error(&with("socket", "path", "path = \"sead.sock\""));
    assert!(
        e.contains("socket.path = sead.sock: must be an absolute path"),
        "{e}"
    );
    let long = format!("path = \"/{}\"", "x".repeat(120));
    assert!(error(&with("socket", "path", &long)).contains("socket.path"));
}

#[test]
fn gains_are_checked_for_the_law() {
    let e = error(&with("controller", "wo", "kp = 0.1"));
    assert!(
        e.contains("controller.kp = 0.1: does not apply to the eeso-mffc controller"),
        "{e}"
    );
    let base = Settings::parse(SIM).expect("sim").controller;
    let keys = GainKeys {
        wo: Some(2.0),
        ..GainKeys::default()
    };
    let e = apply_gains(base, &keys, 0.1)
        .expect_err("wo < wc")
        .to_string();
    assert_eq!(
        e,
        "controller.wo = 2: the observer must be at least as fast as the controller (wo >= wc)"
    );
    let keys = GainKeys {
        wc: Some(f64::NAN),
        ..GainKeys::default()
    };
    assert!(apply_gains(base, &keys, 0.1).is_err());
    let keys = GainKeys {
        wc: Some(12.0),
        ..GainKeys::default()
    };
    let Gains::Eeso(p) = apply_gains(base, &keys, 0.1).expect("retune") else {
        panic!("law changed");
    };
    assert_eq!((p.wc, p.wo, p.torque_limit_nm), (12.0, 200.0, 0.1));
}

#[test]
fn drive_timeouts_are_read_and_checked() {
    let s = Settings::parse(&with("drive", "sdo_timeout_ms", "sdo_timeout_ms = 750")).unwrap();
    assert_eq!(s.drive.sdo_timeout, Duration::from_millis(750));
    assert_eq!(s.drive.state_timeout, Duration::from_millis(200));
    let e = error(&with("drive", "state_timeout_ms", "state_timeout_ms = 0"));
    assert!(
        e.contains("drive.state_timeout_ms") && e.contains('0'),
        "{e}"
    );
    // Left out, they take the documented defaults.
    let s = Settings::parse(&with("drive", "sdo_timeout_ms", "")).unwrap();
    assert_eq!(s.drive.sdo_timeout, Duration::from_millis(100));
}
