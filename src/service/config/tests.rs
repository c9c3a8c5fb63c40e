use std::time::Duration;

use super::*;
use crate::control::Gains;
use crate::rt::lease::Fallback;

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
    assert_eq!(hw.first().reference, ReferenceSettings::ZeroForce);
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
    let base = Settings::parse(SIM).expect("sim").first().controller;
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
    assert_eq!(s.first().drive.sdo_timeout, Duration::from_millis(750));
    assert_eq!(s.first().drive.state_timeout, Duration::from_millis(200));
    let e = error(&with("drive", "state_timeout_ms", "state_timeout_ms = 0"));
    assert!(
        e.contains("drive.state_timeout_ms") && e.contains('0'),
        "{e}"
    );
    // Left out, they take the documented defaults.
    let s = Settings::parse(&with("drive", "sdo_timeout_ms", "")).unwrap();
    assert_eq!(s.first().drive.sdo_timeout, Duration::from_millis(100));
}

#[test]
fn socket_slots_and_lease_keys_are_checked() {
    let s = Settings::parse(SIM).expect("sim.toml");
    assert_eq!(
        (
            s.socket.max_clients,
            s.socket.lease_ms,
            s.socket.on_lease_expired
        ),
        (16, 0, Fallback::ZeroForce)
    );
    let e = error(&with("socket", "max_clients", "max_clients = 0"));
    assert!(
        e.contains("socket.max_clients") && e.contains("1 to 1024"),
        "{e}"
    );
    let e = error(&with("socket", "lease_ms", "lease_ms = 5"));
    assert!(
        e.contains("socket.lease_ms") && e.contains("10 to 600000"),
        "{e}"
    );
    let coast = with("socket", "on_lease_expired", "on_lease_expired = \"coast\"");
    let e = error(&coast);
    let line = format!("line {}", line_of(&coast, "on_lease_expired"));
    assert!(
        e.contains("socket.on_lease_expired") && e.contains("coast") && e.contains(&line),
        "{e}"
    );
    let s = Settings::parse(&with(
        "socket",
        "on_lease_expired",
        "on_lease_expired = \"disable\"",
    ))
    .expect("disable");
    assert_eq!(s.socket.on_lease_expired, Fallback::Disable);
}

#[test]
fn gain_ranges_derive_from_the_period_and_hold_the_configured_gains() {
    let s = Settings::parse(SIM).expect("sim.toml");
    let w = 0.75 * std::f64::consts::PI / 1e-3;
    assert!(
        (s.first().limits.gains.wo_max - w).abs() < 1e-9,
        "{:?}",
        s.first().limits.gains
    );
    // A faster loop allows faster observers.
    let fast = Settings::parse(&with("loop", "period_us", "period_us = 500")).expect("500 µs");
    assert!((fast.first().limits.gains.wo_max - 2.0 * w).abs() < 1e-9);
    // The configured gains are held to the ranges: wo = 3000 at 1 kHz is refused, naming key and range.
    let e = error(&with("controller", "wo", "wo = 3000.0"));
    assert!(
        e.contains("controller.wo") && e.contains("3000") && e.contains("wo_max"),
        "{e}"
    );
    // A narrower range refuses the shipped gains the same way; a range above Nyquist is refused.
    let narrow = with(
        "limits",
        "setpoint_rate_n_per_s",
        "setpoint_rate_n_per_s = 2000.0\nwo_max = 100.0",
    );
    let e = error(&narrow);
    assert!(e.contains("controller.wo") && e.contains("200"), "{e}");
    let e = error(&with(
        "limits",
        "setpoint_rate_n_per_s",
        "setpoint_rate_n_per_s = 2000.0\nwo_max = 4000.0",
    ));
    assert!(e.contains("limits.wo_max") && e.contains("Nyquist"), "{e}");
    let e = error(&with(
        "limits",
        "setpoint_rate_n_per_s",
        "setpoint_rate_n_per_s = 2000.0\nalpha0_min = 1e7",
    ));
    assert!(e.contains("controller.alpha0"), "{e}");
}

#[test]
fn joint_keys_go_together_and_are_checked() {
    let base = "setpoint_rate_n_per_s = 2000.0";
    let s = Settings::parse(&with(
        "limits",
        "setpoint_rate_n_per_s",
        &format!("{base}\njoint_min_rad = -1.0\njoint_max_rad = 1.0\njoint_speed_rad_s = 5.0"),
    ))
    .expect("joint range");
    assert_eq!(
        s.first().limits.joint,
        Some(JointRange {
            min_rad: -1.0,
            max_rad: 1.0,
            margin_rad: DEFAULT_JOINT_MARGIN_RAD,
            wall_nm_per_rad: DEFAULT_JOINT_WALL_NM_PER_RAD,
        })
    );
    assert_eq!(s.first().limits.joint_speed_rad_s, Some(5.0));
    assert_eq!(
        Settings::parse(SIM).expect("sim").first().limits.joint,
        None
    );
    let e = error(&with(
        "limits",
        "setpoint_rate_n_per_s",
        &format!("{base}\njoint_min_rad = -1.0"),
    ));
    assert!(
        e.contains("limits.joint_max_rad") && e.contains("go together"),
        "{e}"
    );
    let e = error(&with(
        "limits",
        "setpoint_rate_n_per_s",
        &format!("{base}\njoint_min_rad = 1.0\njoint_max_rad = -1.0"),
    ));
    assert!(
        e.contains("limits.joint_max_rad") && e.contains("above"),
        "{e}"
    );
    let e = error(&with(
        "limits",
        "setpoint_rate_n_per_s",
        &format!("{base}\njoint_speed_rad_s = -2"),
    ));
    assert!(e.contains("limits.joint_speed_rad_s"), "{e}");
}

#[test]
fn master_supervision_keys_are_validated() {
    let s = Settings::parse(SIM).expect("sim.toml");
    assert_eq!(s.first().drive.master_node_id, 0x7F);
    assert_eq!(s.first().drive.master_heartbeat, Duration::from_millis(10));
    assert_eq!(s.first().drive.master_timeout_ms, 50);
    assert_eq!(s.first().drive.on_master_loss, MasterLoss::QuickStop);
    // 0.15 Nm of 0.1 Nm rated; ramped to zero in 100 ms.
    assert_eq!(s.first().drive.limit_permille, 1500);
    assert_eq!(s.first().drive.torque_slope_permille_per_s(), 15_000);
    let e = error(&with("drive", "master_node_id", "master_node_id = 1"));
    assert!(
        e.contains("drive.master_node_id = 1") && e.contains("drive.node_id"),
        "{e}"
    );
    let e = error(&with(
        "drive",
        "master_timeout_ms",
        "master_timeout_ms = 15",
    ));
    assert!(
        e.contains("drive.master_timeout_ms = 15") && e.contains("twice"),
        "{e}"
    );
    let e = error(&with(
        "drive",
        "on_master_loss",
        "on_master_loss = \"coast\"",
    ));
    assert!(
        e.contains("drive.on_master_loss = coast") && e.contains("quick-stop"),
        "{e}"
    );
    let e = error(&with("sensor", "frame_id", "frame_id = 0x77F"));
    assert!(
        e.contains("drive.master_node_id = 127") && e.contains("0x77F"),
        "{e}"
    );
    let slow = with("loop", "period_us", "period_us = 20000")
        .replace("collect_deadline_us = 500", "collect_deadline_us = 5000");
    let e = error(&slow);
    assert!(
        e.contains("drive.master_heartbeat_ms = 10") && e.contains("loop period"),
        "{e}"
    );
    let e = error(&with("sensor", "lost_max", "lost_max = -1"));
    assert!(e.contains("sensor.lost_max = -1"), "{e}");
    // Optional: a file without the keys gets the defaults.
    let bare: String = SIM
        .lines()
        .filter(|l| {
            ![
                "master_",
                "on_master_loss",
                "quick_stop_ramp_ms",
                "tpdo_missing",
                "lost_",
            ]
            .iter()
            .any(|k| l.starts_with(k))
        })
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        Settings::parse(&bare).expect("defaults").first().drive,
        s.first().drive
    );
}

/// sim.toml with `[[axis]]` tables appended.
fn with_axes(extra: &str) -> String {
    format!("{SIM}\n{extra}")
}

const TWO_AXES: &str = r#"
[group]
fault_policy = "per-axis"
on_peer_fault = "hold"

[[axis]]
name = "hip_l"
node_id = 1
sensor_frame_id = 0x120

[[axis]]
name = "hip_r"
node_id = 2
sensor_frame_id = 0x121
[axis.limits]
torque_nm = 0.1
"#;

#[test]
fn a_file_without_axis_tables_is_one_axis() {
    let s = Settings::parse(SIM).expect("sim");
    assert_eq!(s.axes.len(), 1);
    assert_eq!(s.first().name, SINGLE_AXIS_NAME);
    assert_eq!(s.group, GroupSettings::default());
}

#[test]
fn axis_tables_override_the_top_level_defaults() {
    let s = Settings::parse(&with_axes(TWO_AXES)).expect("two axes");
    let names: Vec<_> = s.axes.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(names, ["hip_l", "hip_r"]);
    assert_eq!((s.axes[0].drive.node_id, s.axes[1].drive.node_id), (1, 2));
    assert_eq!(
        (
            s.axes[0].sensor.params.can_id,
            s.axes[1].sensor.params.can_id
        ),
        (0x120, 0x121)
    );
    assert_eq!(s.axes[0].limits.torque_nm, 0.15);
    assert_eq!(s.axes[1].limits.torque_nm, 0.1);
    // The drive's own limit follows the axis' torque limit.
    assert_eq!(s.axes[1].drive.limit_permille, 1000);
    assert_eq!(s.group.fault_policy, FaultPolicy::PerAxis);
    assert_eq!(s.group.on_peer_fault, PeerFaultReaction::Hold);
    assert_eq!(s.axis_index("hip_r"), Some(1));
}

#[test]
fn an_axis_error_names_the_axis_and_its_line() {
    let text = with_axes(&TWO_AXES.replace("torque_nm = 0.1", "torque_nm = -1.0"));
    let e = error(&text);
    let line = text
        .lines()
        .position(|l| l == "torque_nm = -1.0")
        .expect("line")
        + 1;
    assert!(
        e.starts_with(&format!("axis hip_r: line {line}: limits.torque_nm = -1")),
        "{e}"
    );
}

#[test]
fn duplicate_names_node_ids_and_frames_are_refused() {
    let e = error(&with_axes(&TWO_AXES.replace("\"hip_r\"", "\"hip_l\"")));
    assert!(
        e.contains("axis.name = hip_l") && e.contains("duplicate"),
        "{e}"
    );
    let text = with_axes(&TWO_AXES.replace("node_id = 2", "node_id = 1"));
    let e = error(&text);
    let lines: Vec<&str> = text.lines().collect();
    let line = lines
        .iter()
        .rposition(|l| *l == "node_id = 1")
        .expect("line")
        + 1;
    assert!(
        e.starts_with(&format!("axis hip_r: line {line}: drive.node_id = 0x081")),
        "{e}"
    );
    assert!(e.contains("COB-ID collision"), "{e}");
    let e = error(&with_axes(&TWO_AXES.replace("0x121", "0x120")));
    assert!(
        e.starts_with("axis hip_r:") && e.contains("sensor.frame_id = 0x120"),
        "{e}"
    );
}

#[test]
fn a_sensor_frame_on_another_axis_cob_id_or_the_master_heartbeat_is_refused() {
    // Axis 2's TPDO1 is 0x182.
    let e = error(&with_axes(&TWO_AXES.replace("0x120", "0x182")));
    assert!(
        e.contains("axis hip_l's sensor frame") || e.contains("TPDO1"),
        "{e}"
    );
    assert!(e.contains("0x182") && e.contains("COB-ID collision"), "{e}");
    // sead's own heartbeat 0x77F.
    let e = error(&with_axes(&TWO_AXES.replace("0x121", "0x77F")));
    assert!(e.contains("axis hip_r") && e.contains("0x77F"), "{e}");
    // A drive whose node id is the master's.
    let e = error(&with_axes(
        &TWO_AXES.replace("node_id = 2", "node_id = 127"),
    ));
    assert!(
        e.contains("axis hip_r") && e.contains("must differ from drive.node_id"),
        "{e}"
    );
}

#[test]
fn bus_wide_and_unknown_axis_keys_are_refused() {
    let e = error(&with_axes(&format!(
        "{TWO_AXES}[axis.drive]\nmaster_node_id = 100\n"
    )));
    assert!(
        e.contains("axis hip_r") && e.contains("drive.master_node_id is the bus's"),
        "{e}"
    );
    let e = error(&with_axes(&TWO_AXES.replace("node_id = 2", "nodeid = 2")));
    assert!(e.contains("unknown key `nodeid`"), "{e}");
    let e = error(&with_axes(&TWO_AXES.replace("name = \"hip_r\"\n", "")));
    assert!(e.contains("axis.name") && e.contains("needs a name"), "{e}");
    let e = error(&with_axes(&TWO_AXES.replace("\"hold\"", "\"freeze\"")));
    assert!(e.contains("group.on_peer_fault = freeze"), "{e}");
    let e = error(&with_axes(&TWO_AXES.replace("\"per-axis\"", "\"some\"")));
    assert!(e.contains("group.fault_policy = some"), "{e}");
}

#[test]
fn more_axes_than_the_loop_holds_are_refused() {
    let many: String = (1..=9)
        .map(|i| {
            format!(
                "[[axis]]\nname = \"a{i}\"\nnode_id = {i}\nsensor_frame_id = {}\n",
                0x120 + i
            )
        })
        .collect();
    let e = error(&with_axes(&many));
    assert!(e.contains("at most 8"), "{e}");
}

#[test]
fn several_axes_over_ethercat_need_their_own_subdevices() {
    // ethercat.toml's `[ethercat] position` is a one-axis file's drive (config::ethercat's tests: the rest).
    let text = format!(
        "{}\n{TWO_AXES}",
        include_str!("../../../config/ethercat.toml")
    );
    let e = error(&text);
    assert!(
        e.contains("ethercat.position") && e.contains("ethercat_position"),
        "{e}"
    );
}

#[test]
fn eeso_beyond_its_measured_period_is_noted_naming_the_axis() {
    let shipped = include_str!("../../../config/sim.toml");
    let at = |period_us: u32, law: &str| {
        let text = shipped
            .replace("period_us = 1000", &format!("period_us = {period_us}"))
            .replace("kind = \"eeso-mffc\"", &format!("kind = \"{law}\""));
        Settings::parse(&text).expect("valid").advisories()
    };
    assert!(at(1000, "eeso-mffc").is_empty(), "the shipped period");
    assert!(at(2000, "eeso-mffc").is_empty());
    let notes = at(10_000, "eeso-mffc");
    assert_eq!(notes.len(), 1, "{notes:?}");
    assert!(
        notes[0].starts_with("axis sea: eeso-mffc at a 10 ms period"),
        "{notes:?}"
    );
    assert!(at(10_000, "leso-mffc").is_empty(), "another law");
}
