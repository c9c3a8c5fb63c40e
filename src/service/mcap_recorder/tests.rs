use std::io::{Cursor, Seek, SeekFrom, Write};
use std::sync::{Arc, Mutex};

use super::*;
use crate::control::ModeKind;
use crate::io::actuator::Axis;
use crate::rt::supervisor::{Fault, State};
use crate::service::mcap_messages::CommandNote;
use crate::service::mcap_messages::TelemetryMessage;
use crate::service::mcap_read::read_telemetry;
use crate::service::records;
use sead_wire::Status;

/// A writer whose bytes the test can look at while the recording is still open (what a SIGKILL leaves).
#[derive(Clone, Default)]
struct Storage(Arc<Mutex<Cursor<Vec<u8>>>>);

impl Storage {
    fn bytes(&self) -> Vec<u8> {
        self.0.lock().expect("storage").get_ref().clone()
    }
}

impl Write for Storage {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().expect("storage").write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for Storage {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.0.lock().expect("storage").seek(pos)
    }
}

fn sample(cycle: u64, state: State) -> Sample {
    let t_s = cycle as f64 * 1e-3;
    Sample {
        axis: Axis::FIRST,
        cycle,
        t_s,
        ref_n: 20.0 * (t_s * std::f64::consts::PI).sin(),
        force_n: 19.5 * (t_s * std::f64::consts::PI).sin(),
        cmd_nm: 0.01 * cycle as f64,
        d_hat: -0.5,
        alpha_hat: 1.2e6,
        force_rate_hat: 19.5 * std::f64::consts::PI * (t_s * std::f64::consts::PI).cos(),
        state,
        mode: ModeKind::Tracking,
        wake_latency_ns: 1_000 + cycle,
        compute_ns: 2_000 + cycle,
        sensor_fresh: !cycle.is_multiple_of(7),
        at_limit: cycle.is_multiple_of(11),
        voltage_enabled: true,
        // What a test does not set is the idle sample's (so a field added to `Sample` needs no edit here).
        ..Sample::IDLE
    }
}

/// Enabled, then a sensor fault at cycle 1000, disabled from cycle 2000.
fn state_at(cycle: u64) -> State {
    match cycle {
        0..1000 => State::Enabled,
        1000..2000 => State::Fault {
            cause: Fault::SensorStale,
            drive_off: cycle > 1001,
        },
        _ => State::Disabled,
    }
}

fn config() -> ConfigSource {
    ConfigSource::new(
        Path::new("/etc/sead/sim.toml"),
        "[loop]\nperiod_us = 1000\n".into(),
    )
}

fn recorder(storage: &Storage) -> McapRecorder<Storage> {
    McapRecorder::to_writer(Path::new("t.mcap"), storage.clone(), Some(&config())).expect("open")
}

#[test]
fn the_config_hash_is_sha256_of_the_text() {
    // sha256("abc"), FIPS 180-2's example.
    let c = ConfigSource::new(Path::new("x.toml"), "abc".into());
    assert_eq!(
        c.sha256,
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    );
}

#[test]
fn a_finished_recording_lists_its_channels_schemas_counts_and_config() {
    let storage = Storage::default();
    let mut r = recorder(&storage);
    const N: u64 = 2500;
    for k in 0..N {
        r.write_sample(&sample(k, state_at(k))).expect("sample");
        if k % 100 == 0 {
            let st = Status {
                cycles: k,
                time_s: k as f64 * 1e-3,
                state: state_at(k).name().into(),
                ..Status::default()
            };
            r.write_note(&Note::Status(Box::new(st))).expect("status");
        }
    }
    let cmd = CommandNote {
        client: 3,
        pid: 42,
        request: serde_json::json!({"cmd": "reset"}),
        ok: true,
        error: None,
        queued_cycle: 2000,
        reply_cycle: 2002,
        reply_t_s: 2.002,
        applied_cycle: Some(2000),
    };
    r.write_note(&Note::Command(Box::new(cmd.clone())))
        .expect("command");
    let (sum, _) = r
        .finish(Dropped {
            samples: 5,
            notes: 1,
            frames: 0,
        })
        .expect("finish");
    assert_eq!(sum.telemetry_messages, N);
    assert_eq!((sum.first_cycle, sum.last_cycle), (Some(0), Some(N - 1)));

    let bytes = storage.bytes();
    let read = read_telemetry(&bytes, Axis::FIRST).expect("read");
    assert_eq!((read.points.len() as u64, read.cut), (N, None));
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("a finished file has one");
    // The replay records: CBOR, schemaless (Foxglove decodes CBOR without one).
    let mut replay: Vec<(String, String, u16)> = summary
        .channels
        .values()
        .filter(|c| c.message_encoding == REPLAY_ENCODING)
        .map(|c| {
            let schema = c.schema.as_ref().map_or(0, |s| s.id);
            (c.topic.clone(), c.message_encoding.clone(), schema)
        })
        .collect();
    replay.sort();
    let cbor = |t: &str| (t.to_string(), "cbor".to_string(), 0);
    assert_eq!(
        replay,
        vec![
            cbor(APPLIED_TOPIC),
            cbor("/sead/axis0/inputs"),
            cbor(SNAPSHOT_TOPIC)
        ]
    );
    let mut topics: Vec<(String, String, String)> = summary
        .channels
        .values()
        .filter(|c| c.message_encoding != REPLAY_ENCODING)
        .map(|c| {
            let s = c.schema.as_ref().expect("every channel has a schema");
            (c.topic.clone(), s.name.clone(), s.encoding.clone())
        })
        .collect();
    topics.sort();
    let want = |t: &str, s: &str| (t.to_string(), s.to_string(), "jsonschema".to_string());
    assert_eq!(
        topics,
        vec![
            want("/sead/axis0/telemetry", TELEMETRY_SCHEMA),
            want(COMMAND_TOPIC, COMMAND_SCHEMA),
            want(LOG_TOPIC, LOG_SCHEMA),
            want(STATUS_TOPIC, STATUS_SCHEMA),
        ]
    );
    for s in summary.schemas.values() {
        let schema: serde_json::Value = serde_json::from_slice(&s.data).expect("schema is JSON");
        assert_eq!(schema["type"], "object", "{}", s.name);
    }
    let stats = summary.stats.as_ref().expect("statistics");
    let count = |topic: &str| {
        let id = summary
            .channels
            .values()
            .find(|c| c.topic == topic)
            .expect("channel")
            .id;
        stats.channel_message_counts[&id]
    };
    assert_eq!(count("/sead/axis0/telemetry"), N);
    assert_eq!(
        count("/sead/axis0/inputs"),
        N,
        "one replay record per sample"
    );
    assert_eq!(count(STATUS_TOPIC), 25);
    assert_eq!(count(COMMAND_TOPIC), 1);
    assert_eq!(count(LOG_TOPIC), 4, "start, fault, drive off, disabled");
    assert!(
        summary.chunk_indexes.len() >= 3,
        "2.5 s of loop time is at least 3 chunks"
    );
    for c in &summary.chunk_indexes {
        assert_eq!(c.compression, "lz4");
        let span = (c.message_end_time - c.message_start_time) as f64 / 1e9;
        assert!(span <= CHUNK_SECONDS + 0.0015, "chunk spans {span} s");
    }

    // Every message decodes to what went in.
    let mut telemetry = 0;
    let mut logs = Vec::new();
    for m in mcap::MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("message");
        match m.channel.topic.as_str() {
            "/sead/axis0/telemetry" => {
                let t: TelemetryMessage<'_> = serde_json::from_slice(&m.data).expect("telemetry");
                let s = sample(telemetry, state_at(telemetry));
                assert_eq!(t, records::message(&s));
                telemetry += 1;
            }
            LOG_TOPIC => logs.push(serde_json::from_slice::<LogMessage>(&m.data).expect("log")),
            COMMAND_TOPIC => {
                let c: CommandNote = serde_json::from_slice(&m.data).expect("command");
                assert_eq!(c, cmd);
            }
            _ => {}
        }
    }
    assert_eq!(telemetry, N);
    let texts: Vec<(u8, &str)> = logs.iter().map(|l| (l.level, l.message.as_str())).collect();
    assert_eq!(
        texts,
        vec![
            (2, "cycle 0: recording starts: enabled, mode tracking"),
            (
                4,
                "cycle 1000: fault sensor-stale: zero torque, mode tracking"
            ),
            (
                4,
                "cycle 1002: fault sensor-stale (drive off), mode tracking"
            ),
            (2, "cycle 2000: disabled, mode tracking"),
        ]
    );
    // The log's timestamp is the message's log time: 1 s of loop time apart.
    let ns = |l: &LogMessage| l.timestamp.sec as f64 * 1e9 + f64::from(l.timestamp.nsec);
    assert!((ns(&logs[1]) - ns(&logs[0]) - 1e9).abs() < 1e3);

    let meta = |name: &str| {
        let i = summary
            .metadata_indexes
            .iter()
            .find(|i| i.name == name)
            .expect("metadata");
        mcap::read::metadata(&bytes, i).expect("read").metadata
    };
    let c = meta(CONFIG_METADATA);
    assert_eq!(c["sha256"], config().sha256);
    assert_eq!(c["path"], "/etc/sead/sim.toml");
    let rec = meta(RECORDING_METADATA);
    assert_eq!(rec["telemetry_messages"], N.to_string());
    assert_eq!(rec["last_cycle"], (N - 1).to_string());
    assert_eq!(
        (&*rec["dropped_samples"], &*rec["dropped_notes"]),
        ("5", "1")
    );
    let a = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).expect("attachment");
    assert_eq!(
        (a.name.as_str(), &*a.data),
        ("sim.toml", config().text.as_bytes())
    );
}

#[test]
fn a_recording_cut_short_reads_up_to_its_last_chunk() {
    let storage = Storage::default();
    let mut r = recorder(&storage);
    for k in 0..2500 {
        r.write_sample(&sample(k, State::Enabled)).expect("sample");
    }
    // Not finished: what is on storage is what a SIGKILL now would leave.
    let cut = storage.bytes();
    assert!(
        !matches!(mcap::Summary::read(&cut), Ok(Some(_))),
        "no summary yet"
    );
    let read = read_telemetry(&cut, Axis::FIRST).expect("readable");
    // Chunks close once they span a second of loop time: two are closed (cycles 0 ..= ~2001), the third
    // (up to 2499) is not on storage yet.
    let n = read.points.len() as u64;
    assert!((2001..=2003).contains(&n), "{n} samples readable");
    assert!(
        read.points.iter().zip(0..).all(|(p, k)| p.cycle == k),
        "a contiguous prefix"
    );
    assert!(
        read.cut.is_some(),
        "the reader says the file was not finished"
    );

    // Torn inside the next chunk (a SIGKILL during a write): read at least up to the last whole chunk
    // (the reader may decode some of the torn one's lz4 blocks), never past what was written.
    r.close_chunk().expect("chunk");
    let whole = storage.bytes();
    let torn = &whole[..cut.len() + (whole.len() - cut.len()) / 2];
    let torn = read_telemetry(torn, Axis::FIRST).expect("torn");
    let m = torn.points.len() as u64;
    assert!((n..2500).contains(&m), "{m} samples read from a torn file");
    assert!(torn.points.iter().zip(0..).all(|(p, k)| p.cycle == k));
    assert!(torn.cut.is_some());
    // An idle queue closes the chunk: everything is readable.
    assert_eq!(
        read_telemetry(&whole, Axis::FIRST)
            .expect("idle")
            .points
            .len(),
        2500
    );
}

#[test]
fn non_finite_values_are_null_in_json_and_nan_when_read() {
    let mut s = sample(1, State::Enabled);
    s.alpha_hat = f64::NAN;
    s.d_hat = f64::INFINITY;
    let json = serde_json::to_string(&records::message(&s)).expect("json");
    assert!(json.contains(r#""alpha_hat":null"#), "{json}");
    let back: TelemetryMessage<'_> = serde_json::from_str(&json).expect("read");
    assert!(back.alpha_hat.is_nan() && back.d_hat.is_nan());
    assert_eq!(back.force_n, s.force_n);
}

#[test]
fn a_recording_never_overwrites_and_refuses_what_is_not_a_regular_file() {
    let dir = std::env::temp_dir().join(format!("sead-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("r.mcap");
    let _ = std::fs::remove_file(&path);
    let r = McapRecorder::create(&path, None).expect("create");
    assert!(matches!(
        McapRecorder::create(&path, None),
        Err(McapRecordError::Io(_))
    ));
    r.finish(Dropped::default()).expect("finish");
    let fifo = dir.join("live.mcap");
    let _ = std::fs::remove_file(&fifo);
    nix::unistd::mkfifo(&fifo, nix::sys::stat::Mode::from_bits_truncate(0o600)).expect("mkfifo");
    let e = McapRecorder::create(&fifo, None)
        .err()
        .expect("a FIFO is refused");
    assert!(matches!(e, McapRecordError::NotARegularFile), "{e}");
    assert!(e.to_string().contains(".csv"), "{e}");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

#[test]
fn frames_go_to_one_channel_per_bus_and_one_for_process_data_on_the_loops_time_line() {
    use crate::io::can::{CanErrorKind, CanFrame};
    use crate::io::frame_tap::{Direction, ProcessData, TappedFrame, Wire};
    use crate::service::mcap_frames::{
        CanFrameMessage, PROCESS_DATA_TOPIC, ProcessDataMessage, can_frames_topic,
    };
    use crate::service::mcap_read::read_topic;

    let storage = Storage::default();
    let mut r = recorder(&storage);
    let origin = 1_000_000_000;
    let frame = |cycle: u64, bus, direction, wire| TappedFrame {
        cycle,
        mono_ns: origin + cycle * 1_000_000 + 50_000,
        stamp_ns: None,
        bus,
        direction,
        wire,
    };
    let sync = Wire::Can(CanFrame::new(0x80, &[]).expect("sync"));
    let rpdo = Wire::Can(CanFrame::new(0x201, &[0x0f, 0, 0x10, 0]).expect("rpdo"));
    let mut frames = Vec::new();
    for k in 0..2000 {
        r.write_sample(&sample(k, State::Enabled)).expect("sample");
        frames.push(frame(k, 0, Direction::Tx, sync));
        frames.push(frame(k, 1, Direction::Tx, sync));
        frames.push(frame(k, 0, Direction::Tx, rpdo));
        let pd = ProcessData::new(0, &[1, 2, 3], 3, Some(k));
        frames.push(frame(k, 0, Direction::Rx, Wire::ProcessData(pd)));
        if k % 250 == 0 {
            r.write_frames(&frames, origin).expect("frames");
            frames.clear();
        }
    }
    let bus_off = frame(1999, 1, Direction::Rx, Wire::CanError(CanErrorKind::BusOff));
    frames.push(bus_off);
    r.write_frames(&frames, origin).expect("frames");
    assert_eq!(r.frames(), 4 * 2000 + 1);
    r.finish(Dropped {
        frames: 7,
        ..Dropped::default()
    })
    .expect("finish");

    let bytes = storage.bytes();
    let bus0: Vec<CanFrameMessage> = read_topic(&bytes, &can_frames_topic(0)).expect("bus 0");
    let bus1: Vec<CanFrameMessage> = read_topic(&bytes, &can_frames_topic(1)).expect("bus 1");
    let pd: Vec<ProcessDataMessage> = read_topic(&bytes, PROCESS_DATA_TOPIC).expect("pd");
    assert_eq!((bus0.len(), bus1.len(), pd.len()), (4000, 2001, 2000));
    let syncs = bus0.iter().filter(|m| m.id == Some(0x80)).count();
    assert_eq!(syncs, 2000, "one SYNC per cycle on bus 0");
    let rp = bus0.iter().find(|m| m.id == Some(0x201)).expect("an RPDO1");
    assert_eq!((rp.dir.as_str(), rp.data.as_str()), ("tx", "0f001000"));
    assert_eq!(
        bus1.last().and_then(|m| m.error.as_deref()),
        Some("bus-off")
    );
    let last = pd.last().expect("process data");
    assert_eq!((last.cycle, last.dc_system_time_ns), (1999, Some(1999)));
    assert!((last.t_s - 1.99905).abs() < 1e-9, "{}", last.t_s);

    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("a summary");
    let schema_of = |topic: &str| {
        summary
            .channels
            .values()
            .find(|c| c.topic == topic)
            .and_then(|c| c.schema.as_ref().map(|s| s.name.clone()))
    };
    assert_eq!(
        schema_of("/sead/can0/frames").as_deref(),
        Some("sead.CanFrame")
    );
    assert_eq!(
        schema_of(PROCESS_DATA_TOPIC).as_deref(),
        Some("sead.ProcessData")
    );
    let counts = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == RECORDING_METADATA)
        .expect("counts");
    let meta = mcap::read::metadata(&bytes, counts).expect("metadata");
    assert_eq!(meta.metadata["frames"], "8001");
    assert_eq!(meta.metadata["dropped_frames"], "7");
}
