//! An MCAP recording of the real loop on the in-process simulated SEA, started and stopped through the
//! socket's request handling: the commands sent meanwhile are in it with cycles that bracket where the
//! telemetry shows them taking effect, the status comes at its low rate, the telemetry count is the cycles
//! recorded, and the configuration rides along with its hash.

use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

use sead::service::config::Settings;
use sead::service::mcap_frames::{CanFrameMessage, can_frames_topic};
use sead::service::mcap_messages::{
    COMMAND_TOPIC, CONFIG_METADATA, CommandNote, ConfigSource, RECORDING_METADATA, STATUS_TOPIC,
};
use sead::service::protocol::Status;
use sead::service::server::{Outcome, Shared};
use sead_test_support::inproc::{Daemon, Options};
use sead_test_support::process::temp_dir;

fn reply(
    shared: &Shared,
    session: &mut sead::service::server::Session,
    line: &str,
) -> (bool, Option<String>) {
    match shared.handle_line(session, line) {
        Outcome::Reply(r) => (r.ok, r.error.clone()),
        Outcome::Subscribed { .. } | Outcome::FramesSubscribed { .. } => {
            panic!("no subscription here")
        }
    }
}

#[test]
fn an_mcap_recording_of_the_running_loop_holds_its_commands_status_and_config() {
    let text = include_str!("../config/sim.toml");
    let s = Settings::parse(text).expect("sim.toml");
    // The frames on the tap, as `app::run_with` wires it.
    let daemon = Daemon::start(
        s.clone(),
        Options {
            tap_frames: true,
            config: Some(("config/sim.toml", text.to_string())),
            ..Options::default()
        },
    );
    let shared = daemon.shared.clone();
    let config = ConfigSource::new(Path::new("config/sim.toml"), text.to_string());
    let mut session = shared.session(std::process::id());
    daemon.wait_for(300, |st| st.state == "enabled" && st.cycles > 500);
    assert_eq!(
        shared.status().state,
        "enabled",
        "config/sim.toml enables on start"
    );

    let dir = temp_dir("daemon-mcap");
    let path = dir.join("run.mcap");
    let _ = std::fs::remove_file(&path);
    let record = format!(r#"{{"cmd":"record","path":"{}"}}"#, path.display());
    assert_eq!(reply(&shared, &mut session, &record), (true, None));
    assert_eq!(
        shared.status().recording.as_deref(),
        Some(&*path.display().to_string())
    );
    std::thread::sleep(Duration::from_millis(400));
    assert!(reply(&shared, &mut session, r#"{"cmd":"gains","wc":12}"#).0);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        reply(
            &shared,
            &mut session,
            r#"{"cmd":"mode","mode":"zero-force"}"#
        ),
        (true, None)
    );
    let refused = reply(&shared, &mut session, r#"{"cmd":"reset"}"#);
    assert_eq!(refused, (false, Some("not in fault".into())));
    assert!(
        !reply(
            &shared,
            &mut session,
            r#"{"cmd":"setpoint","force_n":9999}"#
        )
        .0
    );
    std::thread::sleep(Duration::from_millis(800));
    assert_eq!(
        reply(&shared, &mut session, r#"{"cmd":"record-stop"}"#),
        (true, None)
    );
    let after = shared.status();
    assert!(daemon.stop().stopped_safely);

    let bytes = std::fs::read(&path).expect("recording");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("finished");
    let topic = |id: u16| summary.channels[&id].topic.clone();
    let mut telemetry: Vec<serde_json::Value> = Vec::new();
    let mut commands: Vec<CommandNote> = Vec::new();
    let mut status: Vec<Status> = Vec::new();
    for m in mcap::MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("message");
        match topic(m.channel.id).as_str() {
            "/sead/axis0/telemetry" => {
                telemetry.push(serde_json::from_slice(&m.data).expect("json"))
            }
            COMMAND_TOPIC => commands.push(serde_json::from_slice(&m.data).expect("command")),
            STATUS_TOPIC => status.push(serde_json::from_slice(&m.data).expect("status")),
            _ => {}
        }
    }
    let meta: HashMap<String, _> = summary
        .metadata_indexes
        .iter()
        .map(|i| {
            (
                i.name.clone(),
                mcap::read::metadata(&bytes, i).expect("metadata").metadata,
            )
        })
        .collect();

    // The telemetry count is the cycles recorded, as the recording reports it.
    let cycle = |v: &serde_json::Value| v["cycle"].as_u64().expect("cycle");
    let (first, last) = (cycle(&telemetry[0]), cycle(&telemetry[telemetry.len() - 1]));
    let n = telemetry.len() as u64;
    assert!(
        telemetry
            .windows(2)
            .all(|w| cycle(&w[1]) == cycle(&w[0]) + 1),
        "contiguous"
    );
    assert_eq!(last - first + 1, n);
    assert_eq!(
        meta[RECORDING_METADATA]["telemetry_messages"],
        n.to_string()
    );
    assert_eq!(meta[RECORDING_METADATA]["dropped_samples"], "0");
    assert!(
        last < after.cycles && n > 1200,
        "{n} cycles recorded, {} run",
        after.cycles
    );

    // Commands: the three the loop answered (the malformed setpoint never reached it), in order.
    let sent: Vec<(&str, bool)> = commands
        .iter()
        .map(|c| (c.request["cmd"].as_str().expect("cmd"), c.ok))
        .collect();
    assert_eq!(
        sent,
        vec![("gains", true), ("mode", true), ("reset", false)]
    );
    assert_eq!(commands[2].error.as_deref(), Some("not in fault"));
    assert_eq!(commands[0].request["wc"], 12.0);
    for c in &commands {
        assert!(
            first <= c.queued_cycle && c.queued_cycle <= c.reply_cycle && c.reply_cycle <= last
        );
    }
    // The mode change takes effect inside the cycles its note brackets.
    let zero_force = telemetry
        .iter()
        .find(|t| t["mode"] == "zero-force")
        .map(cycle)
        .expect("zero-force in the telemetry");
    let mode = &commands[1];
    assert!(
        (mode.queued_cycle..=mode.reply_cycle).contains(&zero_force),
        "applied at cycle {zero_force}, noted {}..={}",
        mode.queued_cycle,
        mode.reply_cycle
    );

    // Status at its low rate, the configuration with its hash.
    assert!(
        (10..=20).contains(&status.len()),
        "{} status messages in ~1.5 s",
        status.len()
    );
    assert!(status.windows(2).all(|w| w[0].cycles < w[1].cycles));
    assert_eq!(meta[CONFIG_METADATA]["sha256"], config.sha256);
    let a = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).expect("attachment");
    assert_eq!(&*a.data, text.as_bytes());

    // The raw frames, both ways, of every recorded cycle: the SYNC and the drive's RPDO1 out, its TPDO1
    // and the sensor board's frame back (the simulator answers each SYNC within the cycle), each after
    // its cycle's grid time.
    let frames: Vec<CanFrameMessage> =
        sead::service::mcap_read::read_topic(&bytes, &can_frames_topic(0)).expect("frames");
    let node = u32::from(s.first().drive.node_id);
    let sensor = s.first().sensor.params.can_id;
    let t_of: HashMap<u64, f64> = telemetry
        .iter()
        .map(|t| (cycle(t), t["t_s"].as_f64().expect("t_s")))
        .collect();
    let mut per_cycle: HashMap<u64, Vec<(&str, u32)>> = HashMap::new();
    for f in &frames {
        let Some(id) = f.id else { continue };
        per_cycle
            .entry(f.cycle)
            .or_default()
            .push((f.dir.as_str(), id));
        if let Some(&t) = t_of.get(&f.cycle) {
            assert!(
                f.t_s >= t && f.t_s < t + 1.0,
                "cycle {} at {t} s, frame at {} s",
                f.cycle,
                f.t_s
            );
        }
    }
    assert!(
        frames.iter().all(|f| f.cycle >= first),
        "no frame before the first cycle"
    );
    for k in first..=last {
        let seen = per_cycle.get(&k).cloned().unwrap_or_default();
        let count = |dir: &str, id: u32| seen.iter().filter(|&&f| f == (dir, id)).count();
        assert_eq!(
            (
                count("tx", 0x80),
                count("tx", 0x200 + node),
                count("rx", 0x180 + node),
                count("rx", sensor)
            ),
            (1, 1, 1, 1),
            "cycle {k}: {seen:x?}"
        );
    }
    let rpdo = frames
        .iter()
        .find(|f| f.id == Some(0x200 + node))
        .expect("an RPDO1");
    assert_eq!(
        rpdo.data.len(),
        2 * 4,
        "controlword + torque: {}",
        rpdo.data
    );
    assert_eq!(meta[RECORDING_METADATA]["dropped_frames"], "0");
    assert_eq!(meta[RECORDING_METADATA]["frames"], frames.len().to_string());
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
