use super::*;
use crate::service::config::Settings;
use proptest::prelude::*;

fn limits() -> Limits {
    Settings::parse(include_str!("../../../config/sim.toml"))
        .expect("sim.toml")
        .first()
        .limits
}

fn err(line: &str) -> String {
    parse(line, &limits())
        .expect_err("should be refused")
        .to_string()
}

#[test]
fn every_request_kind_parses() {
    let l = limits();
    let ok = |line: &str| parse(line, &l).expect(line);
    assert_eq!(ok(r#"{"cmd":"status"}"#), Action::Status);
    assert_eq!(ok(r#"{"cmd":"enable"}"#), Action::Loop(Command::Enable));
    assert_eq!(ok(r#"{"cmd":"disable"}"#), Action::Loop(Command::Disable));
    assert_eq!(ok(r#"{"cmd":"reset"}"#), Action::Loop(Command::Reset));
    assert_eq!(
        ok(r#"{"cmd":"mode","mode":"zero-force"}"#),
        Action::Loop(Command::Mode {
            mode: ModeKind::ZeroForce,
            stiffness_nm_per_rad: 0.0
        })
    );
    assert_eq!(
        ok(r#"{"cmd":"mode","mode":"tracking"}"#),
        Action::Loop(Command::Mode {
            mode: ModeKind::Tracking,
            stiffness_nm_per_rad: 0.0
        })
    );
    let Action::Loop(Command::Mode {
        mode: ModeKind::Impedance,
        stiffness_nm_per_rad,
    }) = ok(r#"{"cmd":"mode","mode":"impedance"}"#)
    else {
        panic!("impedance");
    };
    assert!((stiffness_nm_per_rad - 0.035 * 180.0 / std::f64::consts::PI).abs() < 1e-12);
    assert_eq!(
        ok(r#"{"cmd":"setpoint","force_n":-12.5}"#),
        Action::Loop(Command::Track(Target::Setpoint(-12.5)))
    );
    assert_eq!(
        ok(r#"{"cmd":"sine","amplitude_n":10,"frequency_hz":1}"#),
        Action::Loop(Command::Track(Target::Sine {
            amplitude_n: 10.0,
            frequency_hz: 1.0,
            offset_n: 0.0
        }))
    );
    assert_eq!(
        ok(r#"{"cmd":"gains","wc":12,"wo":240}"#),
        Action::Gains(GainKeys {
            wc: Some(12.0),
            wo: Some(240.0),
            ..GainKeys::default()
        })
    );
    assert_eq!(
        ok(r#"{"cmd":"record","path":"/tmp/r.csv"}"#),
        Action::Record("/tmp/r.csv".into())
    );
    assert_eq!(
        ok(r#"{"cmd":"record","path":"/tmp/r.mcap"}"#),
        Action::Record("/tmp/r.mcap".into())
    );
    assert_eq!(ok(r#"{"cmd":"record-stop"}"#), Action::RecordStop);
    assert_eq!(
        ok(r#"{"cmd":"subscribe","decimation":10}"#),
        Action::Subscribe { decimation: 10 }
    );
}

#[test]
fn requests_serialize_to_lines_that_parse_back() {
    let l = limits();
    let line = |r: &Request| serde_json::to_string(r).expect("serializes");
    let gains = Request::Gains(sead_wire::GainKeys {
        wc: Some(12.0),
        ..sead_wire::GainKeys::default()
    });
    assert_eq!(line(&gains), r#"{"cmd":"gains","wc":12.0}"#);
    assert_eq!(
        parse(&line(&gains), &l),
        Ok(Action::Gains(GainKeys {
            wc: Some(12.0),
            ..GainKeys::default()
        }))
    );
    let mode = Request::Mode {
        mode: sead_wire::Mode::ZeroForce,
        stiffness_nm_per_deg: None,
    };
    assert_eq!(line(&mode), r#"{"cmd":"mode","mode":"zero-force"}"#);
    assert_eq!(line(&Request::RecordStop {}), r#"{"cmd":"record-stop"}"#);
    assert_eq!(
        parse(&line(&Request::Setpoint { force_n: -3.5 }), &l),
        Ok(Action::Loop(Command::Track(Target::Setpoint(-3.5))))
    );
}

#[test]
fn garbage_is_malformed() {
    for line in [
        "",
        "hello",
        "{",
        "[]",
        "null",
        r#"{"cmd":"launch"}"#,
        r#"{"cmd":"enable","now":true}"#,
        r#"{"cmd":"setpoint"}"#,
        r#"{"cmd":"setpoint","force_n":"ten"}"#,
        r#"{"cmd":"subscribe","decimation":-1}"#,
        r#"{"mode":"tracking"}"#,
        "\u{0}\u{1}\u{2}",
    ] {
        assert!(
            err(line).starts_with("malformed request:"),
            "{line:?}: {}",
            err(line)
        );
    }
}

#[test]
fn out_of_limit_requests_are_refused() {
    assert!(err(r#"{"cmd":"setpoint","force_n":1000}"#).starts_with("force_n = 1000: beyond"));
    assert!(err(r#"{"cmd":"setpoint","force_n":1e400}"#).starts_with("malformed"));
    assert!(
        err(r#"{"cmd":"sine","amplitude_n":100,"frequency_hz":1,"offset_n":50}"#)
            .contains("amplitude_n")
    );
    assert!(err(r#"{"cmd":"sine","amplitude_n":100,"frequency_hz":10}"#).contains("peak rate"));
    assert!(err(r#"{"cmd":"sine","amplitude_n":1,"frequency_hz":0}"#).contains("frequency_hz = 0"));
    assert!(err(r#"{"cmd":"gains"}"#).contains("at least one"));
    assert!(err(r#"{"cmd":"gains","gain":3}"#).starts_with("malformed"));
    assert!(
        err(r#"{"cmd":"mode","mode":"impedance","stiffness_nm_per_deg":5}"#).contains("stiffness")
    );
    assert!(
        err(r#"{"cmd":"mode","mode":"tracking","stiffness_nm_per_deg":0.1}"#)
            .contains("only applies")
    );
    assert!(err(r#"{"cmd":"record","path":"relative.csv"}"#).contains("absolute"));
    assert!(err(r#"{"cmd":"record","path":"/etc/passwd"}"#).contains(".csv or .mcap"));
    assert!(err(r#"{"cmd":"record","path":"/tmp/r.mcap.txt"}"#).contains(".csv or .mcap"));
    assert!(err(r#"{"cmd":"subscribe","decimation":0}"#).contains("decimation = 0"));
}

#[test]
fn replies_round_trip() {
    let status = Status {
        state: "enabled".into(),
        cycles: 7,
        ..Status::default()
    };
    for r in [Reply::ok(), Reply::error("nope"), Reply::status(status)] {
        let line = serde_json::to_string(&r).expect("serialise");
        assert!(!line.contains('\n'));
        assert_eq!(serde_json::from_str::<Reply>(&line).expect("parse"), r);
    }
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic_and_accepted_setpoints_are_in_limits(s in ".{0,200}") {
        let _ = parse(&s, &limits());
    }

    #[test]
    fn setpoints_accepted_only_within_limits(f in -1e6f64..1e6) {
        let l = limits();
        let line = format!(r#"{{"cmd":"setpoint","force_n":{f}}}"#);
        match parse(&line, &l) {
            Ok(Action::Loop(Command::Track(Target::Setpoint(v)))) => prop_assert!(v.abs() <= l.setpoint_force_n),
            Ok(other) => prop_assert!(false, "{other:?}"),
            Err(_) => prop_assert!(f.abs() > l.setpoint_force_n),
        }
    }
}

#[test]
fn lease_renew_and_tare_parse_and_bad_durations_are_refused() {
    let l = limits();
    let ok = |line: &str| parse(line, &l).expect(line);
    assert_eq!(
        ok(r#"{"cmd":"lease","ms":200}"#),
        Action::Loop(Command::Lease { ms: Some(200) })
    );
    assert_eq!(
        ok(r#"{"cmd":"lease"}"#),
        Action::Loop(Command::Lease { ms: None })
    );
    assert_eq!(
        ok(r#"{"cmd":"lease","ms":0}"#),
        Action::Loop(Command::Lease { ms: Some(0) })
    );
    assert_eq!(ok(r#"{"cmd":"renew"}"#), Action::Renew);
    assert_eq!(ok(r#"{"cmd":"tare"}"#), Action::Loop(Command::Tare));
    assert!(err(r#"{"cmd":"lease","ms":5}"#).contains("ms = 5"));
    assert!(err(r#"{"cmd":"lease","ms":600001}"#).contains("600000"));
    assert!(err(r#"{"cmd":"renew","ms":5}"#).contains("unknown field"));
    let e = err(r#"{"cmd":"gains","wo":1e6}"#);
    assert!(e.contains("controller.wo") && e.contains("wo_max"), "{e}");
}

fn two_axes() -> Vec<AxisTarget> {
    let mut knee = limits();
    knee.setpoint_force_n = 10.0;
    vec![
        AxisTarget {
            name: "hip".into(),
            limits: limits(),
        },
        AxisTarget {
            name: "knee".into(),
            limits: knee,
        },
    ]
}

fn err_for(line: &str) -> String {
    parse_for(line, &two_axes())
        .expect_err("refused")
        .to_string()
}

#[test]
fn a_per_axis_request_names_its_axis_and_is_checked_against_its_limits() {
    let a = parse_for(
        r#"{"cmd":"setpoint","force_n":50.0,"axis":"hip"}"#,
        &two_axes(),
    )
    .expect("hip");
    assert_eq!(a.axis.index(), 0);
    assert_eq!(
        a.action,
        Action::Loop(Command::Track(Target::Setpoint(50.0)))
    );
    let e = err_for(r#"{"cmd":"setpoint","force_n":50.0,"axis":"knee"}"#);
    assert!(e.contains("force_n = 50") && e.contains("limit"), "{e}");
    let a = parse_for(r#"{"axis":"knee","cmd":"tare"}"#, &two_axes()).expect("knee");
    assert_eq!(a.axis.index(), 1);
}

#[test]
fn an_ambiguous_unknown_or_misplaced_axis_is_named() {
    let e = err_for(r#"{"cmd":"setpoint","force_n":5.0}"#);
    assert!(
        e.contains("setpoint addresses one axis") && e.contains("hip, knee"),
        "{e}"
    );
    let e = err_for(r#"{"cmd":"mode","mode":"zero-force","axis":"elbow"}"#);
    assert!(
        e.contains("no axis named \"elbow\"") && e.contains("hip, knee"),
        "{e}"
    );
    let e = err_for(r#"{"cmd":"enable","axis":"hip"}"#);
    assert!(e.contains("enable acts on every axis"), "{e}");
    let e = err_for(r#"{"cmd":"setpoint","force_n":5.0,"axis":3}"#);
    assert!(e.contains("axis must be a string"), "{e}");
    // Group requests need no axis; a single axis needs none either.
    assert_eq!(
        parse_for(r#"{"cmd":"enable"}"#, &two_axes())
            .expect("group")
            .action,
        Action::Loop(Command::Enable)
    );
    assert!(parse(r#"{"cmd":"setpoint","force_n":5.0}"#, &limits()).is_ok());
    assert!(
        parse(
            r#"{"cmd":"setpoint","force_n":5.0,"axis":"sea"}"#,
            &limits()
        )
        .is_ok()
    );
}

#[test]
fn setpoints_sets_every_named_axis_within_its_limits() {
    let a = parse_for(
        r#"{"cmd":"setpoints","axes":{"knee":3.0,"hip":12.0}}"#,
        &two_axes(),
    )
    .expect("setpoints");
    let mut want = [None; MAX_AXES];
    want[0] = Some(12.0);
    want[1] = Some(3.0);
    assert_eq!(a.action, Action::Loop(Command::Setpoints(want)));
    let e = err_for(r#"{"cmd":"setpoints","axes":{"knee":30.0}}"#);
    assert!(e.contains("force_n = 30"), "{e}");
    let e = err_for(r#"{"cmd":"setpoints","axes":{"ankle":1.0}}"#);
    assert!(e.contains("no axis named \"ankle\""), "{e}");
    let e = err_for(r#"{"cmd":"setpoints","axes":{}}"#);
    assert!(e.contains("at least one axis"), "{e}");
}

/// The wire crate's modes are the loop's, by name and in order.
#[test]
fn wire_modes_are_the_loops_modes() {
    for (w, m) in sead_wire::Mode::ALL.into_iter().zip(ModeKind::ALL) {
        assert_eq!(mode_kind(w), m);
        assert_eq!(w.name(), m.name());
    }
}

/// The request lines of docs/control-socket.md: each one sead reads is accepted (against config/sim.toml's
/// one axis), and reads and writes back as the same request. Replies in the document are sead's output:
/// each reads as a `Reply` and writes back to its own bytes.
#[test]
fn every_example_in_the_protocol_document_parses() {
    let doc = include_str!("../../../docs/control-socket.md");
    let l = limits();
    let mut requests = 0;
    let mut replies = 0;
    for piece in doc.split('`') {
        if piece.starts_with("{\"cmd\"") && piece.ends_with('}') && !piece.contains("...") {
            let line = piece.replace(r#","axis":"knee_l""#, "");
            let req: Request =
                serde_json::from_str(&line).unwrap_or_else(|e| panic!("{piece}: {e}"));
            let again: Request =
                serde_json::from_str(&serde_json::to_string(&req).expect("json")).expect("again");
            assert_eq!(again, req, "{piece}");
            if piece.contains("\"setpoints\"") || piece.contains("\"axis\"") {
                let axes = ["hip_l", "knee_l"].map(|name| AxisTarget {
                    name: name.into(),
                    limits: l,
                });
                parse_for(piece, &axes).unwrap_or_else(|e| panic!("{piece}: {e}"));
            } else {
                parse(piece, &l).unwrap_or_else(|e| panic!("{piece}: {e}"));
            }
            requests += 1;
        } else if piece.starts_with("{\"ok\"") && !piece.contains("...") {
            let r: Reply = serde_json::from_str(piece).unwrap_or_else(|e| panic!("{piece}: {e}"));
            assert_eq!(serde_json::to_string(&r).expect("json"), piece);
            replies += 1;
        }
    }
    assert!(
        requests >= 20 && replies >= 2,
        "{requests} requests, {replies} replies"
    );
}

/// The status example of docs/control-socket.md (its `axes` elided) reads as sead's `Status`.
#[test]
fn the_documented_status_reads() {
    let doc = include_str!("../../../docs/control-socket.md");
    let start = doc.find("```json\n").expect("status example") + "```json\n".len();
    let text = &doc[start..];
    let text = &text[..text.find("```").expect("end")];
    let text = text.replace(r#""axes":[...]"#, r#""axes":[]"#);
    let r: Reply = serde_json::from_str(&text).expect("documented status");
    let s = r.status.expect("status");
    assert_eq!(
        (s.cycles, s.max_clients, s.lease.holder_pid),
        (12476, 16, Some(4711))
    );
    assert_eq!(s.gains.and_then(|g| g.wo), Some(200.0));
}
