//! Service side (recorder thread, blocking storage IO; never the 1 kHz loop). Telemetry to MCAP (the
//! messages are `service::mcap_messages`): one JSON-encoded channel per axis (`/sead/axis<N>/telemetry`, every field of [`Sample`]), the daemon's
//! status at a low rate (`/sead/status`), state changes as Foxglove `foxglove.Log` messages (`/sead/log`),
//! the socket's commands with the cycles around them (`/sead/commands`), the configuration text as an
//! attachment with its SHA-256 in the `sead.config` metadata, and the counts in `sead.recording` at the end.
//! For exact replay (`service::replay`), CBOR-encoded: per axis and cycle the loop's inputs with the
//! outputs compared (`/sead/axis<N>/inputs`), every command as the loop applied it (`/sead/applied`), the
//! loop's state before the first recorded cycle (`/sead/snapshot`), and the build (`sead.build`).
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

use crate::io::actuator::MAX_AXES;
use crate::io::can_actuators::MAX_BUSES;
use crate::io::frame_tap::TappedFrame;
use crate::rt::channels::Sample;
use crate::service::mcap_frames::{
    CAN_FRAME_SCHEMA, FrameMessage, PROCESS_DATA_SCHEMA, PROCESS_DATA_TOPIC, can_frame_schema,
    can_frames_topic, process_data_schema,
};
use crate::service::mcap_messages::{
    APPLIED_TOPIC, BUILD_METADATA, COMMAND_SCHEMA, COMMAND_TOPIC, CONFIG_METADATA, ConfigSource,
    InputsMessage, LOG_ERROR, LOG_INFO, LOG_SCHEMA, LOG_TOPIC, LogMessage, LogTime, Note,
    RECORDING_METADATA, REPLAY_ENCODING, SNAPSHOT_TOPIC, STATUS_SCHEMA, STATUS_TOPIC,
    TELEMETRY_SCHEMA, build_id, command_schema, inputs_topic, log_schema, status_schema,
    telemetry_schema, telemetry_topic,
};
use crate::service::records;
use crate::service::state_log::StateLog;

/// Longest stretch of loop time one chunk covers: what a SIGKILL can cost at most.
pub const CHUNK_SECONDS: f64 = 1.0;
/// The status channel's period while recording.
pub const STATUS_PERIOD_S: f64 = 0.1;

#[derive(Debug, thiserror::Error)]
pub enum McapRecordError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("encoding a message: {0}")]
    Json(#[from] serde_json::Error),
    #[error("encoding a replay record: {0}")]
    Cbor(String),
    #[error("an MCAP recording needs a new regular file; record into a FIFO as .csv")]
    NotARegularFile,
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

/// What a recording could not keep: samples and notes (status, commands) its queue had no room for,
/// and frames the tap's or its queue had none for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Dropped {
    pub samples: u64,
    pub notes: u64,
    pub frames: u64,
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
    /// Per axis, added with the axis' telemetry channel.
    inputs: [Channel; MAX_AXES],
    applied: Channel,
    snapshot: Channel,
    /// The frames' schemas, and their channels, added with a bus' (or the segment's) first frame.
    frame_schemas: [u16; 2],
    can_frames: [Option<Channel>; MAX_BUSES],
    process_data: Option<Channel>,
    frames: u64,
    /// Loop time of the latest sample (notes without a time of their own are put there) ...
    last_t_s: f64,
    /// ... and such notes before the first sample, put at its time (a chunk spans loop time).
    deferred: Vec<(ChannelRef, Vec<u8>)>,
    clock: Option<LogClock>,
    seen: StateLog,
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
        let telemetry_schema =
            out.add_schema(TELEMETRY_SCHEMA, json, telemetry_schema().as_bytes())?;
        let channel = |out: &mut mcap::Writer<W>, name: &str, schema: &[u8], topic: &str| {
            let s = out.add_schema(name, json, schema)?;
            let id = out.add_channel(s, topic, "json", &BTreeMap::new())?;
            Ok::<_, McapRecordError>(Channel { id, sequence: 0 })
        };
        let schema = |v: serde_json::Value| serde_json::to_vec(&v);
        let status = channel(
            &mut out,
            STATUS_SCHEMA,
            status_schema().as_bytes(),
            STATUS_TOPIC,
        )?;
        let log = channel(&mut out, LOG_SCHEMA, &schema(log_schema())?, LOG_TOPIC)?;
        let commands = channel(
            &mut out,
            COMMAND_SCHEMA,
            &schema(command_schema())?,
            COMMAND_TOPIC,
        )?;
        let cbor = |out: &mut mcap::Writer<W>, topic: &str| {
            let id = out.add_channel(0, topic, REPLAY_ENCODING, &BTreeMap::new())?;
            Ok::<_, McapRecordError>(Channel { id, sequence: 0 })
        };
        let frame_schemas = [
            out.add_schema(
                CAN_FRAME_SCHEMA,
                json,
                &serde_json::to_vec(&can_frame_schema())?,
            )?,
            out.add_schema(
                PROCESS_DATA_SCHEMA,
                json,
                &serde_json::to_vec(&process_data_schema())?,
            )?,
        ];
        let applied = cbor(&mut out, APPLIED_TOPIC)?;
        let snapshot = cbor(&mut out, SNAPSHOT_TOPIC)?;
        out.write_metadata(&mcap::records::Metadata {
            name: BUILD_METADATA.into(),
            metadata: build_id(),
        })?;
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
            inputs: [Channel::default(); MAX_AXES],
            applied,
            snapshot,
            frame_schemas,
            can_frames: [None; MAX_BUSES],
            process_data: None,
            frames: 0,
            last_t_s: 0.0,
            deferred: Vec::new(),
            clock: None,
            seen: StateLog::default(),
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
            ChannelRef::Inputs(i) => &mut self.inputs[i],
            ChannelRef::Applied => &mut self.applied,
            ChannelRef::Snapshot => &mut self.snapshot,
            ChannelRef::CanFrames(b) => self.can_frames[b].get_or_insert_default(),
            ChannelRef::ProcessData => self.process_data.get_or_insert_default(),
        };
        let header = mcap::records::MessageHeader {
            channel_id: ch.id,
            sequence: ch.sequence,
            log_time: time,
            publish_time: time,
        };
        ch.sequence = ch.sequence.wrapping_add(1);
        self.out.write_to_known_channel(&header, &self.buf)?;
        // Frames come in batches a little behind the samples: a chunk starts at the earliest time in it.
        let start = self.chunk_t_s.map_or(t_s, |s| s.min(t_s));
        self.chunk_t_s = Some(start);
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
            let id = self.out.add_channel(
                0,
                &inputs_topic(s.axis),
                REPLAY_ENCODING,
                &BTreeMap::new(),
            )?;
            self.inputs[i] = Channel { id, sequence: 0 };
            self.telemetry_added[i] = true;
        }
        if let Some(t) = self.seen.observe(s) {
            let level = if t.is_fault() { LOG_ERROR } else { LOG_INFO };
            let message = if t.first {
                format!("cycle {}: recording starts: {}", t.cycle, t.describe())
            } else {
                format!("cycle {}: {}", t.cycle, t.describe())
            };
            self.log(s.t_s, level, message, format!("sead/axis{i}"))?;
        }
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &records::message(s))?;
        self.put(ChannelRef::Telemetry(i), s.t_s)?;
        self.cbor(&InputsMessage::of(s))?;
        self.put(ChannelRef::Inputs(i), s.t_s)?;
        self.last_t_s = s.t_s;
        for (which, bytes) in std::mem::take(&mut self.deferred) {
            self.buf = bytes;
            self.put(which, s.t_s)?;
        }
        self.rows += 1;
        self.first_cycle.get_or_insert(s.cycle);
        self.last_cycle = Some(s.cycle);
        Ok(())
    }

    /// Frames the loop's transports tapped (`origin_ns`: the monotonic time of the loop's time 0), each
    /// on its bus' channel (added with its first frame).
    pub fn write_frames(
        &mut self,
        frames: &[TappedFrame],
        origin_ns: u64,
    ) -> Result<(), McapRecordError> {
        for f in frames {
            let (which, t_s) = match FrameMessage::of(f, origin_ns) {
                FrameMessage::Can(m) => {
                    let bus = usize::from(m.bus).min(MAX_BUSES - 1);
                    if self.can_frames[bus].is_none() {
                        let id = self.out.add_channel(
                            self.frame_schemas[0],
                            &can_frames_topic(bus as u8),
                            "json",
                            &BTreeMap::new(),
                        )?;
                        self.can_frames[bus] = Some(Channel { id, sequence: 0 });
                    }
                    self.buf.clear();
                    serde_json::to_writer(&mut self.buf, &m)?;
                    (ChannelRef::CanFrames(bus), m.t_s)
                }
                FrameMessage::ProcessData(m) => {
                    if self.process_data.is_none() {
                        let id = self.out.add_channel(
                            self.frame_schemas[1],
                            PROCESS_DATA_TOPIC,
                            "json",
                            &BTreeMap::new(),
                        )?;
                        self.process_data = Some(Channel { id, sequence: 0 });
                    }
                    self.buf.clear();
                    serde_json::to_writer(&mut self.buf, &m)?;
                    (ChannelRef::ProcessData, m.t_s)
                }
            };
            self.put(which, t_s)?;
            self.frames += 1;
        }
        Ok(())
    }

    /// Frames written.
    pub fn frames(&self) -> u64 {
        self.frames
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
            Note::Applied(a) => {
                self.cbor(a)?;
                self.put_untimed(ChannelRef::Applied)
            }
            Note::Snapshot(snap) => {
                self.cbor(snap)?;
                self.put_untimed(ChannelRef::Snapshot)
            }
        }
    }

    /// `self.buf` at the latest sample's time, or at the first sample's when none came yet.
    fn put_untimed(&mut self, which: ChannelRef) -> Result<(), McapRecordError> {
        if self.rows == 0 {
            self.deferred.push((which, std::mem::take(&mut self.buf)));
            return Ok(());
        }
        self.put(which, self.last_t_s)
    }

    /// `v` as CBOR into `self.buf`.
    fn cbor(&mut self, v: &impl serde::Serialize) -> Result<(), McapRecordError> {
        self.buf.clear();
        ciborium::into_writer(v, &mut self.buf).map_err(|e| McapRecordError::Cbor(e.to_string()))
    }

    /// Write the counts (`sead.recording`), the summary and the indexes, flush: the file is complete.
    /// Gives the writer back.
    pub fn finish(mut self, dropped: Dropped) -> Result<(McapSummary, W), McapRecordError> {
        for (which, bytes) in std::mem::take(&mut self.deferred) {
            self.buf = bytes;
            self.put(which, self.last_t_s)?;
        }
        let opt = |v: Option<u64>| v.map_or_else(String::new, |c| c.to_string());
        self.out.write_metadata(&mcap::records::Metadata {
            name: RECORDING_METADATA.into(),
            metadata: BTreeMap::from([
                ("telemetry_messages".into(), self.rows.to_string()),
                ("first_cycle".into(), opt(self.first_cycle)),
                ("last_cycle".into(), opt(self.last_cycle)),
                ("dropped_samples".into(), dropped.samples.to_string()),
                ("dropped_notes".into(), dropped.notes.to_string()),
                ("frames".into(), self.frames.to_string()),
                ("dropped_frames".into(), dropped.frames.to_string()),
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
    Inputs(usize),
    Applied,
    Snapshot,
    CanFrames(usize),
    ProcessData,
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests;
