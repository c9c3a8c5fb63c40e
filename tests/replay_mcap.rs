//! Exact replay of a recording started mid-run: the real loop on the in-process simulated SEA runs for a
//! while, then `record` (through the socket's request handling) starts an MCAP recording at the loop's
//! state snapshot; meanwhile a gain change, a mode change, a sensor drop (the simulator's fault
//! injection) → fault, then reset and enable. `sea-sim replay` (the binary) then reproduces every
//! recorded command bit for bit; a recording with one corrupted input, and a replay with other gains,
//! do not.

use sead_test_support::replay as replay_support;

use std::path::{Path, PathBuf};
use std::time::Duration;

use sead::service::config::Settings;
use sead::service::replay::{ReplayOptions, read_recording, replay};
use sead::service::server::{Outcome, Shared};
use sead::sim::faults::{DropConfig, FaultsConfig};
use sead_test_support::inproc::{Daemon, Options};

fn reply(shared: &Shared, session: &mut sead::service::server::Session, line: &str) -> bool {
    match shared.handle_line(session, line) {
        Outcome::Reply(r) => r.ok,
        Outcome::Subscribed { .. } | Outcome::FramesSubscribed { .. } => {
            panic!("no subscription here")
        }
    }
}

fn wait_for(shared: &Shared, what: &str, ok: impl Fn(&sead::service::protocol::Status) -> bool) {
    for _ in 0..500 {
        if ok(&shared.status()) {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("{what}: {:?}", shared.status().state);
}

/// Run the loop, record from mid-run, return the file.
fn record(dir: &Path) -> PathBuf {
    let text = include_str!("../config/sim.toml");
    let s = Settings::parse(text).expect("sim.toml");
    // The sensor goes silent for 10 ms at 2.5 s of simulated time: `sensor-stale` (fewer lost frames
    // than `sensor-frames-lost` counts, so a reset clears it).
    let faults = FaultsConfig {
        drop_sensor: Some(DropConfig {
            from_s: 2.5,
            to_s: Some(2.51),
            every: 1,
        }),
        ..FaultsConfig::default()
    };
    let daemon = Daemon::start(
        s,
        Options {
            faults,
            config: Some(("config/sim.toml", text.to_string())),
            ..Options::default()
        },
    );
    let shared = daemon.shared.clone();
    let mut session = shared.session(std::process::id());
    // Running for a while (controller, observer, prefilter all moving) before the recording starts.
    wait_for(&shared, "enabled", |st| {
        st.state == "enabled" && st.cycles > 1200
    });
    assert!(reply(
        &shared,
        &mut session,
        r#"{"cmd":"sine","amplitude_n":20,"frequency_hz":1.5}"#
    ));
    std::thread::sleep(Duration::from_millis(200));
    let path = dir.join("mid-run.mcap");
    let _ = std::fs::remove_file(&path);
    let line = format!(r#"{{"cmd":"record","path":"{}"}}"#, path.display());
    assert!(reply(&shared, &mut session, &line));
    std::thread::sleep(Duration::from_millis(150));
    assert!(reply(&shared, &mut session, r#"{"cmd":"gains","wc":14}"#));
    std::thread::sleep(Duration::from_millis(150));
    assert!(reply(
        &shared,
        &mut session,
        r#"{"cmd":"mode","mode":"zero-force"}"#
    ));
    std::thread::sleep(Duration::from_millis(100));
    assert!(reply(
        &shared,
        &mut session,
        r#"{"cmd":"mode","mode":"tracking"}"#
    ));
    wait_for(&shared, "sensor-stale fault", |st| st.state == "fault");
    // The cause clears at 2.51 s; a reset waits for it.
    std::thread::sleep(Duration::from_millis(150));
    assert!(reply(&shared, &mut session, r#"{"cmd":"reset"}"#));
    assert!(reply(&shared, &mut session, r#"{"cmd":"enable"}"#));
    std::thread::sleep(Duration::from_millis(300));
    assert!(reply(&shared, &mut session, r#"{"cmd":"record-stop"}"#));
    let report = daemon.stop();
    assert!(report.stopped_safely, "{report:?}");
    path
}

fn sea_sim_replay(args: &[&str]) -> (bool, String) {
    sead_test_support::process::sea_sim_replay(args)
}

/// The recording with one axis-0 input changed: its force reading at `cycle` moved by 1 N.
fn corrupt(bytes: &[u8], dir: &Path) -> PathBuf {
    use sead::service::mcap_messages::InputsMessage;
    let stream = mcap::MessageStream::new(bytes).expect("mcap");
    let path = dir.join("corrupt.mcap");
    let _ = std::fs::remove_file(&path);
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&path).expect("create"),
    ))
    .expect("writer");
    let mut channels = std::collections::HashMap::new();
    let mut changed = false;
    for m in stream {
        let m = m.expect("message");
        let mut data = m.data.to_vec();
        if m.channel.topic == "/sead/axis0/inputs" && !changed {
            let mut r: InputsMessage = ciborium::from_reader(&data[..]).expect("cbor");
            if r.cycle % 97 == 50
                && let Some(s) = r.inputs.feedback.sensor.as_mut()
            {
                s.spring_force_n += 1.0;
                changed = true;
                data.clear();
                ciborium::into_writer(&r, &mut data).expect("cbor");
            }
        }
        let id = *channels.entry(m.channel.id).or_insert_with(|| {
            let schema = m.channel.schema.as_ref().map_or(0, |s| {
                w.add_schema(&s.name, &s.encoding, &s.data).expect("schema")
            });
            w.add_channel(
                schema,
                &m.channel.topic,
                &m.channel.message_encoding,
                &m.channel.metadata,
            )
            .expect("channel")
        });
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &data,
        )
        .expect("write");
    }
    // Metadata and the configuration attachment as recorded.
    for r in mcap::read::LinearReader::new(bytes).expect("mcap") {
        match r.expect("record") {
            mcap::records::Record::Metadata(m) => w.write_metadata(&m).expect("metadata"),
            mcap::records::Record::Attachment { header, data, .. } => w
                .attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .expect("attach"),
            _ => {}
        }
    }
    w.finish().expect("finish");
    assert!(changed, "no input was corrupted");
    path
}

#[test]
fn a_recording_started_mid_run_replays_every_command_exactly() {
    let dir = std::env::temp_dir().join(format!("sead-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = record(&dir);
    let bytes = std::fs::read(&path).expect("read");

    // What the recording holds: a snapshot from mid-run, the commands, a fault and its reset.
    let rec = read_recording(&bytes).expect("recording");
    assert!(rec.snapshot.cycle > 1200, "{}", rec.snapshot.cycle);
    let first = *rec.cycles.keys().next().expect("cycles");
    assert_eq!(first, rec.snapshot.cycle);
    replay_support::assert_applied(&rec, &["Retune", "Mode", "Reset", "Enable"]);
    let states = replay_support::axis0_states(&rec);
    assert!(states.iter().any(|s| s.fault().is_some()), "a fault");
    assert_eq!(
        states.last().map(|s| s.name()),
        Some("enabled"),
        "enabled again at the end"
    );

    // The library: every cycle, exact.
    let report = replay(&rec, &ReplayOptions::default()).expect("replay");
    assert_eq!(report.mismatched_cycles, 0, "{}", report.render());
    assert_eq!(report.stopped, None, "{}", report.render());
    assert_eq!(report.cycles as usize, rec.cycles.len());
    assert!(report.cycles > 800, "{}", report.cycles);

    // The binary says the same and exits 0.
    let (ok, out) = sea_sim_replay(&[path.to_str().expect("path")]);
    assert!(ok, "{out}");
    assert!(out.contains("mismatched cycles: 0"), "{out}");

    // One input changed: the replay finds it and exits non-zero.
    let bad = corrupt(&bytes, &dir);
    let (ok, out) = sea_sim_replay(&[bad.to_str().expect("path")]);
    assert!(!ok, "{out}");
    assert!(out.contains("first mismatch: cycle"), "{out}");

    // Other gains: an open-loop difference, labelled, and not zero.
    let other = dir.join("other.toml");
    let text = include_str!("../config/sim.toml");
    let Settings { .. } = Settings::parse(text).expect("sim.toml");
    std::fs::write(&other, with_wc(text, 25.0)).expect("write");
    let (ok, out) = sea_sim_replay(&[
        path.to_str().expect("path"),
        "--config",
        other.to_str().expect("path"),
    ]);
    assert!(ok, "{out}");
    assert!(out.contains("OPEN LOOP"), "{out}");
    let other_rec = ReplayOptions {
        other_config: Some(with_wc(text, 25.0)),
        other_build: false,
    };
    let open = replay(&rec, &other_rec).expect("open loop");
    let d = open.open_loop.expect("open-loop figures")[0];
    assert!(d.max_nm > 0.0 && d.rms_nm > 0.0, "{d:?}");

    // The recorded gain change replayed with another value: a mismatch (the comparison can fail).
    let mut wrong = read_recording(&bytes).expect("recording");
    for a in wrong.applied.values_mut() {
        if let sead::rt::command::Command::Retune(k) = &mut a.envelope.command {
            k.wc = Some(15.0);
        }
    }
    let report = replay(&wrong, &ReplayOptions::default()).expect("replay");
    assert!(report.mismatched_cycles > 0, "{}", report.render());

    std::fs::remove_dir_all(&dir).expect("cleanup");
}

/// `text` with the controller bandwidth `wc` set (the key must be in the file).
fn with_wc(text: &str, wc: f64) -> String {
    let mut done = false;
    let out: Vec<String> = text
        .lines()
        .map(|l| {
            if !done && l.trim_start().starts_with("wc") && l.contains('=') {
                done = true;
                format!("wc = {wc}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(done, "no wc key in the configuration");
    out.join("\n")
}
