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
use sead_wire::Status;

/// The telemetry message and its schema are the wire crate's (one list of values: `sead_wire::telemetry`).
pub use sead_wire::TelemetryMessage;

pub const TELEMETRY_SCHEMA: &str = sead_wire::telemetry::MCAP_TELEMETRY_SCHEMA_NAME;
pub const STATUS_TOPIC: &str = "/sead/status";
pub const STATUS_SCHEMA: &str = sead_wire::telemetry::MCAP_STATUS_SCHEMA_NAME;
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

pub(crate) const LOG_INFO: u8 = 2;
pub(crate) const LOG_ERROR: u8 = 4;

/// The MCAP schemas of telemetry and status: the wire crate's text (generated from its value list).
pub(crate) fn telemetry_schema() -> String {
    sead_wire::telemetry::mcap_telemetry_schema()
}

pub(crate) fn status_schema() -> &'static str {
    sead_wire::telemetry::MCAP_STATUS_SCHEMA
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
