//! The wire format held to what sead and the bridge wrote before this crate (tests/data/wire, captured
//! at a568a54): a change to a name, an order, a default or a number's formatting fails here.

use proptest::prelude::*;

use crate::compat::{csv_as_of, json_as_of};
use crate::telemetry::{line_schema, mcap_telemetry_schema};
use crate::*;

macro_rules! fixture {
    ($name:literal) => {
        include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/data/wire/",
            $name
        ))
    };
}

/// Parse a line as `T` and write it again: the same bytes (values added to the list since the line was
/// written aside, `compat`).
fn same_bytes<T: serde::Serialize + serde::de::DeserializeOwned>(line: &str) {
    let v: T = serde_json::from_str(line).unwrap_or_else(|e| panic!("{line}: {e}"));
    let again = serde_json::to_string(&v).expect("serialise");
    assert_eq!(json_as_of(line, &again), line);
}

#[test]
fn requests_write_and_read_as_before() {
    for line in fixture!("requests.jsonl").lines() {
        same_bytes::<Request>(line);
    }
}

#[test]
fn replies_and_status_write_as_before() {
    for line in fixture!("replies.jsonl").lines() {
        same_bytes::<Reply>(line);
    }
    let status = fixture!("replies.jsonl")
        .lines()
        .nth(3)
        .expect("status line");
    let r: Reply = serde_json::from_str(status).expect("status");
    let s = r.status.expect("status");
    assert_eq!(s.axes.len(), 2);
    assert_eq!(s.axes[1].gains.and_then(|g| g.kp), Some(0.1));
    assert_eq!(s.lease.holder_pid, Some(4711));
}

/// Every reply a running sead wrote (tests/data/wire/socket_exchange.jsonl: status, errors, gains, telemetry
/// lines) reads into these types and writes back to the same bytes; every request it was sent that it
/// accepted as a request reads.
#[test]
fn a_recorded_exchange_reads_and_writes_back_byte_for_byte() {
    let mut replies = 0;
    let mut lines = 0;
    for pair in fixture!("socket_exchange.jsonl").lines() {
        let pair: serde_json::Value = serde_json::from_str(pair).expect("pair");
        let reply = pair["reply"].as_str().expect("reply");
        match pair["req"].as_str() {
            Some(req) => {
                same_bytes::<Reply>(reply);
                replies += 1;
                let parsed = serde_json::from_str::<Request>(req);
                if !reply.contains("malformed request") && !req.contains("\"axis\"") {
                    assert!(parsed.is_ok(), "{req}");
                }
            }
            None => {
                same_bytes::<TelemetryLine>(reply);
                lines += 1;
            }
        }
    }
    assert!(
        replies > 25 && lines == 3,
        "{replies} replies, {lines} lines"
    );
}

#[test]
fn telemetry_lines_write_as_before_and_null_is_not_a_number() {
    // Lines written from values: the same bytes as the fixture (NaN and ∞ as null).
    let lines: Vec<&str> = fixture!("telemetry_lines.jsonl").lines().collect();
    let json = |l: &TelemetryLine| serde_json::to_string(l).expect("json");
    assert_eq!(json_as_of(lines[0], &json(&line_a())), lines[0]);
    assert_eq!(json_as_of(lines[1], &json(&line_b())), lines[1]);
}

/// A line with `values` set by name (values added to the list later stay 0).
fn with_values(mut line: TelemetryLine, values: &[(&str, f64)]) -> TelemetryLine {
    for &(name, v) in values {
        *line.value_mut(name).expect("a value of the list") = v;
    }
    line
}

fn line_a() -> TelemetryLine {
    let line = TelemetryLine {
        axis: "sea".into(),
        axis_index: 0,
        cycle: 12476,
        t_s: 12.476,
        state: "enabled".into(),
        fault: None,
        mode: "tracking".into(),
        wake_latency_us: 49.213,
        compute_us: 10.801,
        ..TelemetryLine::default()
    };
    with_values(
        line,
        &[
            ("ref_n", 19.9),
            ("force_n", 19.812345678901234),
            ("cmd_nm", 0.012),
            ("d_hat", -0.5),
            ("alpha_hat", 1.2e6),
            ("force_rate_hat", -42.5),
        ],
    )
}

fn line_b() -> TelemetryLine {
    let line = TelemetryLine {
        axis: "knee_l".into(),
        axis_index: 1,
        cycle: 3,
        t_s: 0.003,
        state: "fault".into(),
        fault: Some("sensor-stale".into()),
        mode: "impedance".into(),
        wake_latency_us: 12.345,
        compute_us: 2.5,
        ..TelemetryLine::default()
    };
    with_values(
        line,
        &[
            ("ref_n", 0.0),
            ("force_n", 1.25),
            ("cmd_nm", -0.0),
            ("d_hat", f64::NAN),
            ("alpha_hat", 1e-300),
            ("force_rate_hat", f64::INFINITY),
        ],
    )
}

#[test]
fn a_line_of_a_sead_before_force_rate_hat_reads_it_as_zero_but_the_first_values_are_required() {
    let old = r#"{"t_s":1.5,"ref_n":2.0,"force_n":1.9,"cmd_nm":0.01,"d_hat":0.1,"alpha_hat":1e6,"state":"enabled","fault":null,"mode":"tracking","wake_latency_us":40.0,"compute_us":9.0}"#;
    let t: TelemetryLine = serde_json::from_str(old).expect("old line");
    assert_eq!((t.force_rate_hat, t.axis_index, t.cycle), (0.0, 0, 0));
    let no_ref = old.replace(r#""ref_n":2.0,"#, "");
    assert!(serde_json::from_str::<TelemetryLine>(&no_ref).is_err());
}

#[test]
fn the_csv_header_and_rows_are_as_before() {
    let mut csv = fixture!("recording.csv").lines();
    let header = csv.next().expect("header");
    assert!(CSV_HEADER.starts_with(header), "added columns go last");
    assert_eq!(CSV_HEADER.split(',').count(), 7 + VALUES.len());
    for (line, want) in [line_a(), line_b()].iter().zip(csv) {
        let mut row = Vec::new();
        line.write_csv(&mut row).expect("row");
        let row = String::from_utf8(row).expect("utf8");
        assert_eq!(row.split(',').count(), CSV_HEADER.split(',').count());
        assert_eq!(csv_as_of(header, row.trim_end()), want);
    }
}

#[test]
fn mcap_messages_and_schemas_are_as_before() {
    for line in fixture!("mcap_telemetry.jsonl").lines() {
        let m: TelemetryMessage = serde_json::from_str(line).expect(line);
        assert_eq!(
            json_as_of(line, &serde_json::to_string(&m).expect("json")),
            line
        );
    }
    let second = fixture!("mcap_telemetry.jsonl")
        .lines()
        .nth(1)
        .expect("line");
    let m: TelemetryMessage = serde_json::from_str(second).expect("message");
    assert!(
        m.d_hat.is_nan() && m.force_rate_hat.is_nan(),
        "null reads as NaN"
    );
    let mut schemas = fixture!("mcap_schemas.jsonl").lines();
    let telemetry = schemas.next().expect("telemetry schema");
    assert_eq!(json_as_of(telemetry, &mcap_telemetry_schema()), telemetry);
    assert_eq!(schemas.next(), Some(telemetry::MCAP_STATUS_SCHEMA));
    // A message of a recording before force_rate_hat: NaN.
    let old = second.replace(r#""force_rate_hat":null,"#, "");
    let m: TelemetryMessage = serde_json::from_str(&old).expect("old message");
    assert!(m.force_rate_hat.is_nan());
}

/// The Foxglove schema: the same properties, in the same order, with the same types as the bridge's
/// hand-written one; only the values' descriptions now come from the list (as the MCAP schema's do).
#[test]
fn the_foxglove_schema_has_the_fields_and_types_of_before() {
    let before = fixture!("foxglove_telemetry_schema.json").trim_end();
    let now = line_schema();
    let strip = |s: &str| -> Vec<(String, String)> {
        let v: serde_json::Value = serde_json::from_str(s).expect("schema");
        assert_eq!(v["title"], "sead.Telemetry");
        // serde_json's map is sorted: the order comes from the text.
        let order: Vec<String> = s
            .lines()
            .skip(1)
            .map(|l| l.split('"').nth(1).expect("key").to_string())
            .collect();
        order
            .into_iter()
            .map(|k| {
                let mut p = v["properties"][&k].clone();
                if VALUES.iter().any(|f| f.name == k) {
                    p.as_object_mut().expect("property").remove("description");
                }
                (k, p.to_string())
            })
            .collect()
    };
    assert_eq!(strip(&json_as_of(before, &now)), strip(before));
    let v: serde_json::Value = serde_json::from_str(&now).expect("schema");
    assert_eq!(
        v["properties"]["force_rate_hat"]["description"],
        "observer's force-rate estimate F_hat' (N/s)"
    );
}

/// The socket line's fields are the schema's properties, in order.
#[test]
fn the_line_schema_names_every_field_of_a_line() {
    let keys = |s: &str| -> Vec<String> {
        s.lines()
            .skip(1)
            .map(|l| l.split('"').nth(1).expect("key").to_string())
            .collect()
    };
    let line = serde_json::to_string(&line_a()).expect("json");
    let fields: Vec<String> = line
        .trim_matches(['{', '}'])
        .split(',')
        .map(|kv| kv.split('"').nth(1).expect("key").to_string())
        .collect();
    assert_eq!(keys(&line_schema()), fields);
}

#[test]
fn modes_and_gain_keys() {
    for m in Mode::ALL {
        assert_eq!(Mode::from_name(m.name()), Some(m));
        assert_eq!(
            serde_json::to_string(&m).expect("json"),
            format!("\"{}\"", m.name())
        );
    }
    assert_eq!(Mode::from_name("fast"), None);
    let e = serde_json::from_str::<Request>(r#"{"cmd":"mode","mode":"fast"}"#)
        .expect_err("unknown mode")
        .to_string();
    assert!(
        e.starts_with(
            "unknown variant `fast`, expected one of `tracking`, `zero-force`, `impedance`"
        ),
        "{e}"
    );
    assert!(serde_json::from_str::<GainKeys>(r#"{"wx":1}"#).is_err());
}

#[test]
fn a_request_for_an_axis_carries_it_last() {
    let req = Request::Setpoint { force_n: 12.5 };
    let line = serde_json::to_string(&ForAxis {
        request: &req,
        axis: Some("knee_l"),
    })
    .expect("json");
    assert_eq!(line, r#"{"cmd":"setpoint","force_n":12.5,"axis":"knee_l"}"#);
    let line = serde_json::to_string(&ForAxis {
        request: &Request::Enable {},
        axis: None,
    })
    .expect("json");
    assert_eq!(line, r#"{"cmd":"enable"}"#);
}

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>().prop_filter("finite", |x| x.is_finite()),
        Just(0.0),
        Just(-0.0),
        Just(f64::MIN_POSITIVE),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// A line survives JSON bit for bit (finite values; JSON has no NaN, which becomes null).
    #[test]
    fn telemetry_lines_round_trip_through_json(
        axis in "[a-z_0-9]{0,12}", index in 0usize..8, cycle in any::<u64>(),
        x in proptest::array::uniform9(finite()), fault in proptest::option::of("[a-z-]{1,20}"),
        state in "(disabled|enabled|fault)", mode in proptest::sample::select(MODES.to_vec()),
    ) {
        let mut line = TelemetryLine {
            axis, axis_index: index, cycle, t_s: x[0], state, fault, mode: mode.to_string(),
            wake_latency_us: x[1], compute_us: x[2], ..TelemetryLine::default()
        };
        for (v, x) in VALUES.iter().zip(x.iter().skip(3).cycle()) {
            *line.value_mut(v.name).expect("value") = *x;
        }
        let json = serde_json::to_string(&line).expect("json");
        let back: TelemetryLine = serde_json::from_str(&json).expect("read back");
        prop_assert_eq!(serde_json::to_string(&back).expect("json"), json);
        let mut back = back;
        for v in VALUES {
            let a = *line.clone().value_mut(v.name).expect("value");
            let b = *back.value_mut(v.name).expect("value");
            prop_assert_eq!(a.to_bits(), b.to_bits(), "{}", v.name);
        }
        prop_assert_eq!(back, line);
    }
}

/// The MCAP status schema (hand-written text, as before) names every field of `Status` but the per-axis
/// list, and nothing else: a field added to `Status` without it fails here.
#[test]
fn the_mcap_status_schema_names_the_status_fields() {
    let schema: serde_json::Value =
        serde_json::from_str(telemetry::MCAP_STATUS_SCHEMA).expect("schema");
    let mut named: Vec<String> = schema["properties"]
        .as_object()
        .expect("properties")
        .keys()
        .cloned()
        .collect();
    let status = serde_json::to_value(Status::default()).expect("json");
    let mut fields: Vec<String> = status
        .as_object()
        .expect("object")
        .keys()
        .filter(|k| *k != "axes")
        .cloned()
        .collect();
    named.sort();
    fields.sort();
    assert_eq!(named, fields);
}
