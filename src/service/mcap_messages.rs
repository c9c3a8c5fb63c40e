//! Service side (not the 1 kHz loop). What sead's MCAP recordings hold, shared by the writer
//! (`service::mcap_recorder`) and the readers (`service::mcap_read`, tests): the topics, the JSON messages
//! and their JSON Schemas, the metadata names, and the configuration source a recording carries.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::control::ModeKind;
use crate::io::actuator::Axis;
use crate::rt::channels::{AppliedAt, Envelope, Sample};
use crate::rt::snapshot::{CycleInputs, LoopSnapshot};
use crate::rt::supervisor::State;
use crate::service::protocol::Status;

pub const TELEMETRY_SCHEMA: &str = "sead.Telemetry";
pub const STATUS_TOPIC: &str = "/sead/status";
pub const STATUS_SCHEMA: &str = "sead.Status";
pub const LOG_TOPIC: &str = "/sead/log";
/// Foxglove's Log panel recognises this schema name.
pub const LOG_SCHEMA: &str = "foxglove.Log";
pub const COMMAND_TOPIC: &str = "/sead/commands";
pub const COMMAND_SCHEMA: &str = "sead.Command";
/// Metadata written first: the configuration's path and SHA-256 (its text is the attachment).
pub const CONFIG_METADATA: &str = "sead.config";
/// Metadata written by `finish`: what the recording holds and lost.
pub const RECORDING_METADATA: &str = "sead.recording";
/// Metadata: the build that recorded (`version`, `commit`); a replay by another build says so.
pub const BUILD_METADATA: &str = "sead.build";
/// What exact replay reads (`service::replay`), CBOR-encoded (f64 bit-exact, NaN and infinities
/// included; Foxglove decodes CBOR without a schema): per axis and cycle the loop's inputs and the
/// outputs a replay compares, ...
pub const REPLAY_ENCODING: &str = "cbor";
/// ... every command as the loop applied it (its ack), ...
pub const APPLIED_TOPIC: &str = "/sead/applied";
/// ... and the loop's state before the first recorded cycle.
pub const SNAPSHOT_TOPIC: &str = "/sead/snapshot";

/// One axis' replay record topic.
pub fn inputs_topic(axis: Axis) -> String {
    format!("/sead/axis{}/inputs", axis.index())
}

/// The build this process is: the crate version and, when the build was given one (`SEAD_GIT_COMMIT`
/// in the environment of `cargo build`), the git commit.
pub fn build_id() -> BTreeMap<String, String> {
    BTreeMap::from([
        ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        (
            "commit".to_string(),
            option_env!("SEAD_GIT_COMMIT").unwrap_or("").to_string(),
        ),
    ])
}

/// One axis in one cycle, for replay: what the loop read and what it answered.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct InputsMessage {
    pub cycle: u64,
    pub inputs: CycleInputs,
    /// The outputs a replay compares (bit for bit).
    pub cmd_nm: f64,
    pub ref_n: f64,
    pub state: State,
    pub mode: ModeKind,
}

impl InputsMessage {
    pub fn of(s: &Sample) -> Self {
        Self {
            cycle: s.cycle,
            inputs: s.inputs,
            cmd_nm: s.cmd_nm,
            ref_n: s.ref_n,
            state: s.state,
            mode: s.mode,
        }
    }
}

/// One command as the loop applied it (from its ack).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct AppliedMessage {
    pub at: AppliedAt,
    pub envelope: Envelope,
    pub ok: bool,
}

/// The topic of one axis' telemetry.
pub fn telemetry_topic(axis: Axis) -> String {
    format!("/sead/axis{}/telemetry", axis.index())
}

/// The configuration the daemon started from, as recordings carry it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConfigSource {
    pub path: String,
    pub text: String,
    /// SHA-256 of `text`, lowercase hex (what `sha256sum` prints for the file).
    pub sha256: String,
}

impl ConfigSource {
    pub fn new(path: &Path, text: String) -> Self {
        let sha256 = Sha256::digest(text.as_bytes())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        Self {
            path: path.display().to_string(),
            text,
            sha256,
        }
    }

    /// Read the file; the recording names it by its absolute path when there is one.
    pub fn read(path: &Path) -> std::io::Result<Self> {
        let text = std::fs::read_to_string(path)?;
        let path = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        Ok(Self::new(&path, text))
    }
}

/// One socket command as the recording keeps it. The loop's acknowledgement does not say the cycle it
/// applied the command in, so the recording brackets it: applied in `queued_cycle..=reply_cycle`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CommandNote {
    /// Connection number (0: the daemon itself, e.g. a SIGHUP gain reload).
    pub client: u64,
    pub pid: u32,
    /// The request as it arrived (a JSON object).
    pub request: serde_json::Value,
    pub ok: bool,
    pub error: Option<String>,
    /// The loop's cycle count when the request was queued ...
    pub queued_cycle: u64,
    /// ... and when its reply was sent.
    pub reply_cycle: u64,
    /// Loop time of the reply (s).
    pub reply_t_s: f64,
    /// The cycle whose boundary applied it (from the loop's ack; `None`: not a loop command, or no ack).
    #[serde(default)]
    pub applied_cycle: Option<u64>,
}

/// What the recorder thread is given besides samples.
#[derive(Clone, Debug, PartialEq)]
pub enum Note {
    Status(Box<Status>),
    Command(Box<CommandNote>),
    Applied(Box<AppliedMessage>),
    Snapshot(Box<LoopSnapshot>),
}

/// One telemetry message: every field of [`Sample`].
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TelemetryMessage<'a> {
    pub axis: u8,
    pub cycle: u64,
    #[serde(deserialize_with = "null_is_nan")]
    pub t_s: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub ref_n: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub force_n: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub cmd_nm: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub d_hat: f64,
    #[serde(deserialize_with = "null_is_nan")]
    pub alpha_hat: f64,
    /// Absent in recordings made before it was recorded (read as NaN).
    #[serde(default = "nan", deserialize_with = "null_is_nan")]
    pub force_rate_hat: f64,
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

impl TelemetryMessage<'static> {
    pub fn of(s: &Sample) -> Self {
        Self {
            axis: s.axis.index() as u8,
            cycle: s.cycle,
            t_s: s.t_s,
            ref_n: s.ref_n,
            force_n: s.force_n,
            cmd_nm: s.cmd_nm,
            d_hat: s.d_hat,
            alpha_hat: s.alpha_hat,
            force_rate_hat: s.force_rate_hat,
            state: s.state.name(),
            fault: s.state.fault().map(|f| f.name()),
            drive_off: matches!(
                s.state,
                State::Fault {
                    drive_off: true,
                    ..
                }
            ),
            mode: s.mode.name(),
            wake_latency_ns: s.wake_latency_ns,
            compute_ns: s.compute_ns,
            sensor_fresh: s.sensor_fresh,
            at_limit: s.at_limit,
            voltage_enabled: s.voltage_enabled,
        }
    }
}

/// `foxglove.Log` (JSON): the fields Foxglove's Log panel reads.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LogMessage {
    pub timestamp: LogTime,
    /// 1 debug, 2 info, 3 warning, 4 error, 5 fatal.
    pub level: u8,
    pub message: String,
    pub name: String,
    pub file: String,
    pub line: u32,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct LogTime {
    pub sec: u64,
    pub nsec: u32,
}

fn nan() -> f64 {
    f64::NAN
}

/// JSON has no NaN: serde_json writes a non-finite number as `null`, read back as NaN.
fn null_is_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

pub(crate) const LOG_INFO: u8 = 2;
pub(crate) const LOG_ERROR: u8 = 4;

pub(crate) fn telemetry_schema() -> serde_json::Value {
    // A non-finite value is written as null (JSON has no NaN).
    let num = |d: &str| serde_json::json!({"type": ["number", "null"], "description": d});
    let int = |d: &str| serde_json::json!({"type": "integer", "description": d});
    let boolean = |d: &str| serde_json::json!({"type": "boolean", "description": d});
    let text = |d: &str| serde_json::json!({"type": "string", "description": d});
    serde_json::json!({
        "title": TELEMETRY_SCHEMA,
        "description": "one axis, one control cycle",
        "type": "object",
        "properties": {
            "axis": int("axis index"),
            "cycle": int("loop cycle"),
            "t_s": num("loop time (s)"),
            "ref_n": num("force reference F_d (N)"),
            "force_n": num("measured spring force F (N)"),
            "cmd_nm": num("motor torque command u (Nm)"),
            "d_hat": num("observer's disturbance estimate"),
            "alpha_hat": num("estimated input gain (N/(Nm s^2))"),
            "force_rate_hat": num("observer's force-rate estimate F_hat' (N/s)"),
            "state": text("disabled, enabled or fault"),
            "fault": {"type": ["string", "null"], "description": "the latched fault's name"},
            "drive_off": boolean("in a fault: the drive has been told to disable"),
            "mode": text("tracking, zero-force or impedance"),
            "wake_latency_ns": int("wake-up latency of this cycle (ns)"),
            "compute_ns": int("compute time of this cycle (ns)"),
            "sensor_fresh": boolean("a valid sensor frame arrived this cycle"),
            "at_limit": boolean("the command sat at the torque limit"),
            "voltage_enabled": boolean("the drive's power stage is supplied (false under STO)"),
        },
    })
}

pub(crate) fn status_schema() -> serde_json::Value {
    let pct = serde_json::json!({"type": "object", "properties": {
        "p50": {"type": "number"}, "p99": {"type": "number"},
        "p999": {"type": "number"}, "max": {"type": "number"}}});
    serde_json::json!({
        "title": STATUS_SCHEMA,
        "description": "the control socket's status reply (docs/control-socket.md)",
        "type": "object",
        "properties": {
            "state": {"type": "string"}, "fault": {"type": ["string", "null"]},
            "mode": {"type": "string"}, "time_s": {"type": "number"},
            "cycles": {"type": "integer"}, "overruns": {"type": "integer"},
            "missed_periods": {"type": "integer"}, "telemetry_dropped": {"type": "integer"},
            "force_n": {"type": "number"}, "reference_n": {"type": "number"},
            "command_nm": {"type": "number"},
            "wake_latency_us": pct, "compute_us": pct, "frame_to_command_us": pct,
            "cmd_tv_nm_per_s": {"type": "number"}, "at_limit_pct": {"type": "number"},
            "drive_voltage_enabled": {"type": "boolean"},
            "recording": {"type": ["string", "null"]}, "realtime": {"type": "boolean"},
            "lease": {"type": "object"}, "clients": {"type": "integer"},
            "max_clients": {"type": "integer"}, "force_zero_n": {"type": "number"},
            "spring_zero_lsb": {"type": "number"},
            "law": {"type": ["string", "null"], "description": "the law axis 0 runs"},
            "gains": {"type": ["object", "null"], "description": "the gains axis 0's law runs"},
        },
    })
}

pub(crate) fn log_schema() -> serde_json::Value {
    serde_json::json!({
        "title": LOG_SCHEMA,
        "type": "object",
        "properties": {
            "timestamp": {"type": "object", "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0}}},
            "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
    })
}

pub(crate) fn command_schema() -> serde_json::Value {
    serde_json::json!({
        "title": COMMAND_SCHEMA,
        "description": "a socket command; applied by the loop at the boundary of applied_cycle (queued_cycle <= applied_cycle <= reply_cycle)",
        "type": "object",
        "properties": {
            "client": {"type": "integer"}, "pid": {"type": "integer"},
            "request": {"type": "object"}, "ok": {"type": "boolean"},
            "error": {"type": ["string", "null"]},
            "queued_cycle": {"type": "integer"}, "reply_cycle": {"type": "integer"},
            "reply_t_s": {"type": "number"},
            "applied_cycle": {"type": ["integer", "null"]},
        },
    })
}
