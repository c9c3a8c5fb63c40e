//! Service side (recorder thread, blocking storage IO; never the 1 kHz loop). Telemetry to MCAP: one
//! JSON-encoded channel per axis (`/sead/axis<N>/telemetry`, every field of [`Sample`]), the daemon's
//! status at a low rate (`/sead/status`), state changes as Foxglove `foxglove.Log` messages (`/sead/log`),
//! the socket's commands with the cycles around them (`/sead/commands`), the configuration text as an
//! attachment with its SHA-256 in the `sead.config` metadata, and the counts in `sead.recording` at the end.
//!
//! Chunks are lz4-compressed and closed every [`CHUNK_SECONDS`] of loop time (and when the queue goes
//! idle), so a recording cut by SIGKILL stays readable up to its last closed chunk; `finish` writes the
//! summary and indexes. Message times are the loop's own time mapped onto the wall clock once, at the
//! first record: the spacing is the loop's, the absolute time is good to the fan-out's latency.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::io::actuator::{Axis, MAX_AXES};
use crate::rt::channels::Sample;
use crate::rt::supervisor::State;
use crate::service::protocol::Status;

/// Longest stretch of loop time one chunk covers: what a SIGKILL can cost at most.
pub const CHUNK_SECONDS: f64 = 1.0;
/// The status channel's period while recording.
pub const STATUS_PERIOD_S: f64 = 0.1;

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

/// The topic of one axis' telemetry.
pub fn telemetry_topic(axis: Axis) -> String {
    format!("/sead/axis{}/telemetry", axis.index())
}

#[derive(Debug, thiserror::Error)]
pub enum McapRecordError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("encoding a message: {0}")]
    Json(#[from] serde_json::Error),
    #[error(
        "an MCAP recording needs a new regular file (it seeks back to index its chunks); record a FIFO as .csv"
    )]
    NotARegularFile,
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

    pub fn read(path: &Path) -> std::io::Result<Self> {
        Ok(Self::new(path, std::fs::read_to_string(path)?))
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
}

/// What the recorder thread is given besides samples.
#[derive(Clone, Debug, PartialEq)]
pub enum Note {
    Status(Box<Status>),
    Command(Box<CommandNote>),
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

/// JSON has no NaN: serde_json writes a non-finite number as `null`, read back as NaN.
fn null_is_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

const LOG_INFO: u8 = 2;
const LOG_ERROR: u8 = 4;

fn telemetry_schema() -> serde_json::Value {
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

fn status_schema() -> serde_json::Value {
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
        },
    })
}

fn log_schema() -> serde_json::Value {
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

fn command_schema() -> serde_json::Value {
    serde_json::json!({
        "title": COMMAND_SCHEMA,
        "description": "a socket command; applied by the loop in queued_cycle..=reply_cycle",
        "type": "object",
        "properties": {
            "client": {"type": "integer"}, "pid": {"type": "integer"},
            "request": {"type": "object"}, "ok": {"type": "boolean"},
            "error": {"type": ["string", "null"]},
            "queued_cycle": {"type": "integer"}, "reply_cycle": {"type": "integer"},
            "reply_t_s": {"type": "number"},
        },
    })
}

/// Loop time → MCAP log time (ns since the epoch), fixed at the first record.
#[derive(Clone, Copy, Debug)]
struct LogClock {
    offset_ns: i128,
}

impl LogClock {
    fn at(t_s: f64) -> Self {
        let wall = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        Self {
            offset_ns: wall - loop_ns(t_s),
        }
    }

    fn log_time(self, t_s: f64) -> u64 {
        (loop_ns(t_s) + self.offset_ns).clamp(0, i128::from(u64::MAX)) as u64
    }
}

fn loop_ns(t_s: f64) -> i128 {
    if t_s.is_finite() {
        (t_s * 1e9).round() as i128
    } else {
        0
    }
}

#[derive(Clone, Copy, Default)]
struct Channel {
    id: u16,
    sequence: u32,
}

/// What one axis looked like in its previous sample (for state-change events).
#[derive(Clone, Copy, PartialEq)]
struct Seen {
    state: State,
    mode: crate::control::ModeKind,
}

/// What a finished recording holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct McapSummary {
    pub telemetry_messages: u64,
    pub first_cycle: Option<u64>,
    pub last_cycle: Option<u64>,
}

/// An open MCAP recording.
pub struct McapRecorder<W: Write + Seek = BufWriter<File>> {
    path: PathBuf,
    out: mcap::Writer<W>,
    telemetry_schema: u16,
    /// Per axis; `id` is `None` until the axis' first sample adds its channel.
    telemetry: [Channel; MAX_AXES],
    status: Channel,
    log: Channel,
    commands: Channel,
    telemetry_added: [bool; MAX_AXES],
    clock: Option<LogClock>,
    seen: [Option<Seen>; MAX_AXES],
    rows: u64,
    first_cycle: Option<u64>,
    last_cycle: Option<u64>,
    /// Loop time the open chunk started at; `None` when no chunk is open.
    chunk_t_s: Option<f64>,
    buf: Vec<u8>,
}

impl McapRecorder {
    /// Create a new file (never overwrites one).
    pub fn create(path: &Path, config: Option<&ConfigSource>) -> Result<Self, McapRecordError> {
        let file = match OpenOptions::new().write(true).create_new(true).open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let regular = std::fs::metadata(path).is_ok_and(|m| m.is_file());
                return Err(if regular {
                    e.into()
                } else {
                    McapRecordError::NotARegularFile
                });
            }
            Err(e) => return Err(e.into()),
        };
        Self::to_writer(path, BufWriter::new(file), config)
    }
}

impl<W: Write + Seek> McapRecorder<W> {
    /// A recording into any seekable writer (`path` names it in messages).
    pub fn to_writer(
        path: &Path,
        w: W,
        config: Option<&ConfigSource>,
    ) -> Result<Self, McapRecordError> {
        let mut out = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            // Each chunk is built in memory and written whole when it closes: a file cut short ends at
            // a complete chunk, not inside one whose length was still to be patched in.
            .disable_seeking(true)
            .profile("")
            .library(format!("sead {}", env!("CARGO_PKG_VERSION")))
            .create(w)?;
        let json = "jsonschema";
        let telemetry_schema = out.add_schema(
            TELEMETRY_SCHEMA,
            json,
            &serde_json::to_vec(&telemetry_schema())?,
        )?;
        let channel = |out: &mut mcap::Writer<W>, name: &str, schema, topic: &str| {
            let s = out.add_schema(name, json, &serde_json::to_vec(&schema)?)?;
            let id = out.add_channel(s, topic, "json", &BTreeMap::new())?;
            Ok::<_, McapRecordError>(Channel { id, sequence: 0 })
        };
        let status = channel(&mut out, STATUS_SCHEMA, status_schema(), STATUS_TOPIC)?;
        let log = channel(&mut out, LOG_SCHEMA, log_schema(), LOG_TOPIC)?;
        let commands = channel(&mut out, COMMAND_SCHEMA, command_schema(), COMMAND_TOPIC)?;
        if let Some(c) = config {
            let now = wall_ns();
            out.write_metadata(&mcap::records::Metadata {
                name: CONFIG_METADATA.into(),
                metadata: BTreeMap::from([
                    ("path".into(), c.path.clone()),
                    ("sha256".into(), c.sha256.clone()),
                    ("bytes".into(), c.text.len().to_string()),
                ]),
            })?;
            out.attach(&mcap::Attachment {
                log_time: now,
                create_time: now,
                name: Path::new(&c.path)
                    .file_name()
                    .map_or_else(|| c.path.clone(), |n| n.to_string_lossy().into_owned()),
                media_type: "application/toml".into(),
                data: Cow::Borrowed(c.text.as_bytes()),
            })?;
        }
        // Schemas, channels and the configuration are on storage before the first sample.
        out.flush()?;
        Ok(Self {
            path: path.to_path_buf(),
            out,
            telemetry_schema,
            telemetry: [Channel::default(); MAX_AXES],
            telemetry_added: [false; MAX_AXES],
            status,
            log,
            commands,
            clock: None,
            seen: [None; MAX_AXES],
            rows: 0,
            first_cycle: None,
            last_cycle: None,
            chunk_t_s: None,
            buf: Vec::with_capacity(512),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Telemetry messages written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    fn clock(&mut self, t_s: f64) -> LogClock {
        *self.clock.get_or_insert_with(|| LogClock::at(t_s))
    }

    /// Write `self.buf` on `which` at loop time `t_s`; closes the chunk once it spans `CHUNK_SECONDS`.
    fn put(&mut self, which: ChannelRef, t_s: f64) -> Result<(), McapRecordError> {
        let time = self.clock(t_s).log_time(t_s);
        let ch = match which {
            ChannelRef::Telemetry(i) => &mut self.telemetry[i],
            ChannelRef::Status => &mut self.status,
            ChannelRef::Log => &mut self.log,
            ChannelRef::Commands => &mut self.commands,
        };
        let header = mcap::records::MessageHeader {
            channel_id: ch.id,
            sequence: ch.sequence,
            log_time: time,
            publish_time: time,
        };
        ch.sequence = ch.sequence.wrapping_add(1);
        self.out.write_to_known_channel(&header, &self.buf)?;
        let start = *self.chunk_t_s.get_or_insert(t_s);
        if t_s - start >= CHUNK_SECONDS {
            self.close_chunk()?;
        }
        Ok(())
    }

    /// Close the open chunk and flush it to storage (readable from here on whatever happens next).
    pub fn close_chunk(&mut self) -> Result<(), McapRecordError> {
        if self.chunk_t_s.take().is_some() {
            self.out.flush()?;
        }
        Ok(())
    }

    pub fn write_sample(&mut self, s: &Sample) -> Result<(), McapRecordError> {
        let i = s.axis.index();
        if !self.telemetry_added[i] {
            let id = self.out.add_channel(
                self.telemetry_schema,
                &telemetry_topic(s.axis),
                "json",
                &BTreeMap::new(),
            )?;
            self.telemetry[i] = Channel { id, sequence: 0 };
            self.telemetry_added[i] = true;
        }
        let now = Seen {
            state: s.state,
            mode: s.mode,
        };
        if self.seen[i] != Some(now) {
            let level = if s.state.fault().is_some() {
                LOG_ERROR
            } else {
                LOG_INFO
            };
            let what = match s.state {
                State::Fault {
                    cause,
                    drive_off: true,
                } => format!("fault {} (drive off)", cause.name()),
                State::Fault { cause, .. } => format!("fault {}", cause.name()),
                _ => s.state.name().to_string(),
            };
            let message = match self.seen[i] {
                None => format!(
                    "cycle {}: recording starts: {what}, mode {}",
                    s.cycle,
                    s.mode.name()
                ),
                Some(_) => format!("cycle {}: {what}, mode {}", s.cycle, s.mode.name()),
            };
            self.seen[i] = Some(now);
            self.log(s.t_s, level, message, format!("sead/axis{i}"))?;
        }
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &TelemetryMessage::of(s))?;
        self.put(ChannelRef::Telemetry(i), s.t_s)?;
        self.rows += 1;
        self.first_cycle.get_or_insert(s.cycle);
        self.last_cycle = Some(s.cycle);
        Ok(())
    }

    fn log(
        &mut self,
        t_s: f64,
        level: u8,
        message: String,
        name: String,
    ) -> Result<(), McapRecordError> {
        let ns = self.clock(t_s).log_time(t_s);
        let msg = LogMessage {
            timestamp: LogTime {
                sec: ns / 1_000_000_000,
                nsec: (ns % 1_000_000_000) as u32,
            },
            level,
            message,
            name,
            file: String::new(),
            line: 0,
        };
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &msg)?;
        self.put(ChannelRef::Log, t_s)
    }

    pub fn write_note(&mut self, n: &Note) -> Result<(), McapRecordError> {
        self.buf.clear();
        match n {
            Note::Status(s) => {
                serde_json::to_writer(&mut self.buf, s)?;
                self.put(ChannelRef::Status, s.time_s)
            }
            Note::Command(c) => {
                serde_json::to_writer(&mut self.buf, c)?;
                self.put(ChannelRef::Commands, c.reply_t_s)
            }
        }
    }

    /// Write the counts (`sead.recording`), the summary and the indexes, flush: the file is complete.
    /// Gives the writer back.
    pub fn finish(
        mut self,
        dropped_samples: u64,
        dropped_notes: u64,
    ) -> Result<(McapSummary, W), McapRecordError> {
        let opt = |v: Option<u64>| v.map_or_else(String::new, |c| c.to_string());
        self.out.write_metadata(&mcap::records::Metadata {
            name: RECORDING_METADATA.into(),
            metadata: BTreeMap::from([
                ("telemetry_messages".into(), self.rows.to_string()),
                ("first_cycle".into(), opt(self.first_cycle)),
                ("last_cycle".into(), opt(self.last_cycle)),
                ("dropped_samples".into(), dropped_samples.to_string()),
                ("dropped_notes".into(), dropped_notes.to_string()),
            ]),
        })?;
        self.out.finish()?;
        let mut w = self.out.into_inner();
        w.flush()?;
        let summary = McapSummary {
            telemetry_messages: self.rows,
            first_cycle: self.first_cycle,
            last_cycle: self.last_cycle,
        };
        Ok((summary, w))
    }
}

#[derive(Clone, Copy)]
enum ChannelRef {
    Telemetry(usize),
    Status,
    Log,
    Commands,
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests;
