//! The telemetry record. [`telemetry_values!`] is the one list of the loop's per-cycle values; everything
//! that carries them is generated from it: the socket's [`TelemetryLine`], the MCAP [`TelemetryMessage`],
//! [`CSV_HEADER`] and [`TelemetryLine::write_csv`], the MCAP and Foxglove JSON schemas, [`VALUES`] (which
//! the bridge turns into its ROS 2 message and CDR layout), and in sead the conversion from the loop's
//! sample. Adding a value: one line in the list (plus the loop filling the sample's field of that name).
//!
//! The fields around the values (axis, cycle, time, state, mode, latencies) differ per record on purpose:
//! the socket line names the axis and gives latencies in µs for people, the MCAP message keeps the loop's
//! integers (ns, flags); they are written out below, once per record.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

/// The loop's per-cycle values, in wire order: `name: type, "unit", "what it is";`. `first` are the
/// values of the first protocol (required when read); `added` came later: read as 0 (socket line) or NaN
/// (MCAP) when absent, and after `axis` in the CSV (a reader by position sees the old columns unchanged).
/// A new value goes at the end of `added`; its name is the loop sample's field (`rt::channels::Sample`).
///
/// Calls `$then! { first { ... } added { ... } }`, so that other crates generate their own records
/// (sead's conversion from its sample, the bridge's ROS message) from the same list.
#[macro_export]
macro_rules! telemetry_values {
    ($then:ident) => {
        $then! {
            first {
                ref_n: f64, "N", "force reference F_d";
                force_n: f64, "N", "measured spring force F";
                cmd_nm: f64, "Nm", "motor torque command u";
                d_hat: f64, "", "observer's disturbance estimate";
                alpha_hat: f64, "N/(Nm s^2)", "estimated input gain";
            }
            added {
                force_rate_hat: f64, "N/s", "observer's force-rate estimate F_hat'";
            }
        }
    };
}

/// A value's JSON Schema and ROS 2 type names (values are numbers; f64 is the one kind today).
pub trait ValueType {
    const JSON: &'static str;
    const ROS: &'static str;
}

impl ValueType for f64 {
    const JSON: &'static str = "number";
    const ROS: &'static str = "float64";
}

/// One entry of the list, for code that writes schemas.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ValueField {
    pub name: &'static str,
    /// JSON Schema type (`number`) and ROS 2 type (`float64`).
    pub json_type: &'static str,
    pub ros_type: &'static str,
    /// SI unit; empty when it has none.
    pub unit: &'static str,
    pub doc: &'static str,
    /// Came after the first protocol (see [`telemetry_values!`]).
    pub added: bool,
}

impl ValueField {
    /// `doc (unit)`, or `doc` without a unit: the schemas' description.
    pub fn description(&self) -> String {
        if self.unit.is_empty() {
            self.doc.to_string()
        } else {
            format!("{} ({})", self.doc, self.unit)
        }
    }
}

macro_rules! records {
    (
        first { $($f:ident: $ft:ty, $fu:literal, $fd:literal;)* }
        added { $($a:ident: $at:ty, $au:literal, $ad:literal;)* }
    ) => {
        /// Every value of the list, in wire order.
        pub const VALUES: &[ValueField] = &[
            $(ValueField { name: stringify!($f), json_type: <$ft as ValueType>::JSON,
                ros_type: <$ft as ValueType>::ROS, unit: $fu, doc: $fd, added: false },)*
            $(ValueField { name: stringify!($a), json_type: <$at as ValueType>::JSON,
                ros_type: <$at as ValueType>::ROS, unit: $au, doc: $ad, added: true },)*
        ];

        /// A CSV recording's header: the first protocol's columns, then `axis` (the axis' index), then the
        /// values added since.
        pub const CSV_HEADER: &str = concat!(
            "t_s", $(",", stringify!($f),)* ",state,fault,mode,wake_latency_us,compute_us,axis",
            $(",", stringify!($a),)*
        );

        /// One telemetry line sent to a subscriber (`subscribe`), one axis in one cycle.
        #[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
        pub struct TelemetryLine {
            /// The axis' name (`[[axis]] name`).
            #[serde(default)]
            pub axis: String,
            /// The axis' index in the configuration (the MCAP topics' and the CSV's axis, the live
            /// view's channel).
            #[serde(default)]
            pub axis_index: usize,
            /// The loop's cycle count: consecutive lines of one axis differ by the decimation; a larger
            /// step is a sample lost on the way (a missed period skips `t_s`, not the cycle).
            #[serde(default)]
            pub cycle: u64,
            pub t_s: f64,
            $(#[doc = $fd] pub $f: $ft,)*
            $(#[doc = $ad] #[serde(default)] pub $a: $at,)*
            pub state: String,
            pub fault: Option<String>,
            pub mode: String,
            pub wake_latency_us: f64,
            pub compute_us: f64,
        }

        impl TelemetryLine {
            /// A value by its name in the list (`None`: no value of that name). Lets code and tests
            /// that fill values by name stay as they are when one is added.
            pub fn value_mut(&mut self, name: &str) -> Option<&mut f64> {
                match name {
                    $(stringify!($f) => Some(&mut self.$f),)*
                    $(stringify!($a) => Some(&mut self.$a),)*
                    _ => None,
                }
            }

            /// One CSV row (the columns of [`CSV_HEADER`]): time to µs, latencies to ns, values exact.
            pub fn write_csv(&self, w: &mut impl std::io::Write) -> std::io::Result<()> {
                write!(w, "{:.6}", self.t_s)?;
                $(write!(w, ",{}", self.$f)?;)*
                write!(
                    w,
                    ",{},{},{},{:.3},{:.3},{}",
                    self.state,
                    self.fault.as_deref().unwrap_or(""),
                    self.mode,
                    self.wake_latency_us,
                    self.compute_us,
                    self.axis_index,
                )?;
                $(write!(w, ",{}", self.$a)?;)*
                writeln!(w)
            }
        }

        /// One MCAP telemetry message (`/sead/axis<N>/telemetry`): every field of the loop's sample.
        #[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
        pub struct TelemetryMessage<'a> {
            pub axis: u8,
            pub cycle: u64,
            #[serde(deserialize_with = "null_is_nan")]
            pub t_s: f64,
            $(#[serde(deserialize_with = "null_is_nan")] pub $f: $ft,)*
            $(
                /// Absent in recordings made before it was recorded (read as NaN).
                #[serde(default = "nan", deserialize_with = "null_is_nan")]
                pub $a: $at,
            )*
            #[serde(borrow)]
            pub state: &'a str,
            #[serde(borrow)]
            pub fault: Option<&'a str>,
            /// In a fault: the drive has been told to disable.
            pub drive_off: bool,
            #[serde(borrow)]
            pub mode: &'a str,
            pub wake_latency_ns: u64,
            pub compute_ns: u64,
            pub sensor_fresh: bool,
            pub at_limit: bool,
            pub voltage_enabled: bool,
        }
    };
}

telemetry_values!(records);

fn nan() -> f64 {
    f64::NAN
}

/// JSON has no NaN: serde_json writes a non-finite number as `null`, read back as NaN.
fn null_is_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// MCAP schema names.
pub const MCAP_TELEMETRY_SCHEMA_NAME: &str = "sead.Telemetry";
pub const MCAP_STATUS_SCHEMA_NAME: &str = "sead.Status";

/// A JSON string literal.
fn quote(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if u32::from(c) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// `{"description":..,"type":..}` with the keys sorted, as serde_json writes a map.
fn described(description: &str, ty: &str) -> String {
    format!(r#"{{"description":{},"type":{ty}}}"#, quote(description))
}

/// The JSON Schema of [`TelemetryMessage`] as an MCAP recording carries it: compact, keys sorted (the
/// bytes sead wrote with serde_json before this crate; tests/data/wire/mcap_schemas.jsonl).
pub fn mcap_telemetry_schema() -> String {
    // A non-finite value is written as null (JSON has no NaN).
    let mut props: Vec<(&str, String)> = vec![
        ("axis", described("axis index", r#""integer""#)),
        ("cycle", described("loop cycle", r#""integer""#)),
        ("t_s", described("loop time (s)", r#"["number","null"]"#)),
        (
            "state",
            described("disabled, enabled or fault", r#""string""#),
        ),
        (
            "fault",
            described("the latched fault's name", r#"["string","null"]"#),
        ),
        (
            "drive_off",
            described(
                "in a fault: the drive has been told to disable",
                r#""boolean""#,
            ),
        ),
        (
            "mode",
            described("tracking, zero-force or impedance", r#""string""#),
        ),
        (
            "wake_latency_ns",
            described("wake-up latency of this cycle (ns)", r#""integer""#),
        ),
        (
            "compute_ns",
            described("compute time of this cycle (ns)", r#""integer""#),
        ),
        (
            "sensor_fresh",
            described("a valid sensor frame arrived this cycle", r#""boolean""#),
        ),
        (
            "at_limit",
            described("the command sat at the torque limit", r#""boolean""#),
        ),
        (
            "voltage_enabled",
            described(
                "the drive's power stage is supplied (false under STO)",
                r#""boolean""#,
            ),
        ),
    ];
    for v in VALUES {
        let ty = format!(r#"[{},"null"]"#, quote(v.json_type));
        props.push((v.name, described(&v.description(), &ty)));
    }
    props.sort_by(|a, b| a.0.cmp(b.0));
    let props: Vec<String> = props
        .iter()
        .map(|(k, v)| format!("{}:{v}", quote(k)))
        .collect();
    format!(
        r#"{{"description":"one axis, one control cycle","properties":{{{}}},"title":{},"type":"object"}}"#,
        props.join(","),
        quote(MCAP_TELEMETRY_SCHEMA_NAME)
    )
}

/// The JSON Schema of the socket's [`TelemetryLine`], as the bridge's Foxglove channels carry it: the
/// line's fields in order, one per line.
pub fn line_schema() -> String {
    let prop = |name: &str, body: String| format!("{}:{body}", quote(name));
    let desc = |name: &str, ty: &str, d: &str| {
        prop(
            name,
            format!(r#"{{"type":{ty},"description":{}}}"#, quote(d)),
        )
    };
    let mut props = vec![
        desc("axis", r#""string""#, "the axis' name ([[axis]] name)"),
        desc(
            "axis_index",
            r#""integer""#,
            "the axis' index in sead's configuration (absent: 0)",
        ),
        desc(
            "cycle",
            r#""integer""#,
            "the loop's cycle count (a missed period skips t_s, not the cycle)",
        ),
        desc("t_s", r#""number""#, "loop time, s"),
    ];
    for v in VALUES {
        props.push(desc(v.name, &quote(v.json_type), &v.description()));
    }
    props.extend([
        prop(
            "state",
            r#"{"type":"string","enum":["disabled","enabled","fault"]}"#.into(),
        ),
        prop("fault", r#"{"type":["string","null"]}"#.into()),
        prop(
            "mode",
            format!(
                r#"{{"type":"string","enum":[{}]}}"#,
                crate::MODES.map(quote).join(",")
            ),
        ),
        desc("wake_latency_us", r#""number""#, "loop wake-up latency, us"),
        desc("compute_us", r#""number""#, "cycle compute time, us"),
    ]);
    format!(
        "{{\"title\":\"sead.Telemetry\",\"type\":\"object\",\"properties\":{{\n{}}}}}",
        props.join(",\n")
    )
}

/// The JSON Schema of `/sead/status` in an MCAP recording (the socket's `status` object; compact, keys
/// sorted as serde_json wrote it).
pub const MCAP_STATUS_SCHEMA: &str = concat!(
    r#"{"description":"the control socket's status reply (docs/control-socket.md)","properties":{"#,
    r#""at_limit_pct":{"type":"number"},"clients":{"type":"integer"},"cmd_tv_nm_per_s":{"type":"number"},"#,
    r#""command_nm":{"type":"number"},"compute_us":{"properties":{"max":{"type":"number"},"#,
    r#""p50":{"type":"number"},"p99":{"type":"number"},"p999":{"type":"number"}},"type":"object"},"#,
    r#""cycles":{"type":"integer"},"drive_voltage_enabled":{"type":"boolean"},"#,
    r#""fault":{"type":["string","null"]},"force_n":{"type":"number"},"force_zero_n":{"type":"number"},"#,
    r#""frame_to_command_us":{"properties":{"max":{"type":"number"},"p50":{"type":"number"},"#,
    r#""p99":{"type":"number"},"p999":{"type":"number"}},"type":"object"},"#,
    r#""gains":{"description":"the gains axis 0's law runs","type":["object","null"]},"#,
    r#""law":{"description":"the law axis 0 runs","type":["string","null"]},"lease":{"type":"object"},"#,
    r#""max_clients":{"type":"integer"},"missed_periods":{"type":"integer"},"mode":{"type":"string"},"#,
    r#""overruns":{"type":"integer"},"realtime":{"type":"boolean"},"#,
    r#""recording":{"type":["string","null"]},"reference_n":{"type":"number"},"#,
    r#""spring_zero_lsb":{"type":"number"},"state":{"type":"string"},"#,
    r#""telemetry_dropped":{"type":"integer"},"time_s":{"type":"number"},"#,
    r#""wake_latency_us":{"properties":{"max":{"type":"number"},"p50":{"type":"number"},"#,
    r#""p99":{"type":"number"},"p999":{"type":"number"}},"type":"object"}},"#,
    r#""title":"sead.Status","type":"object"}"#
);
