use super::*;
use crate::control::ModeKind;
use crate::rt::supervisor::State;
use crate::service::config::Settings;

fn shared() -> Shared {
    let s = Settings::parse(include_str!("../../../../config/sim.toml")).expect("sim.toml");
    Shared::new(
        Arc::new(Channels::new(64)),
        s.first().limits,
        s.socket,
        false,
    )
}

fn sample(cycle: u64) -> Sample {
    Sample::enabled_at(cycle)
}

fn reply(sh: &Shared, line: &str) -> Reply {
    match sh.handle_line(&mut sh.session(0), line) {
        Outcome::Reply(r) => *r,
        Outcome::Subscribed { .. } | Outcome::FramesSubscribed { .. } => panic!("subscribed"),
    }
}

#[test]
fn garbage_and_refused_requests_queue_nothing() {
    let sh = shared();
    for line in [
        "",
        "{{{{",
        "\u{7f}garbage",
        r#"{"cmd":"setpoint","force_n":1e9}"#,
        r#"{"cmd":"gains","wc":-3}"#,
        r#"{"cmd":"gains","wo":1e6}"#,
        r#"{"cmd":"gains","kd":1e9}"#,
        r#"{"cmd":"lease","ms":5}"#,
    ] {
        let r = reply(&sh, line);
        assert!(!r.ok && r.error.is_some(), "{line:?}");
    }
    assert!(sh.ch.commands.is_empty(), "nothing reached the loop");
    let r = reply(&sh, r#"{"cmd":"status"}"#);
    assert!(r.ok && r.status.is_some());
}

#[test]
fn subscribers_get_every_nth_sample_and_leave_when_gone() {
    let sh = shared();
    let Outcome::Subscribed { rx, .. } =
        sh.handle_line(&mut sh.session(0), r#"{"cmd":"subscribe","decimation":10}"#)
    else {
        panic!("not subscribed");
    };
    for k in 0..100 {
        sh.ch.telemetry.push(sample(k)).expect("queue");
        if k % 32 == 0 {
            sh.fan_out();
        }
    }
    assert_eq!(sh.fan_out(), 3);
    let got: Vec<u64> = rx.try_iter().map(|s| s.cycle).collect();
    assert_eq!(got, (0..10).map(|i| i * 10 + 9).collect::<Vec<_>>());
    drop(rx);
    sh.ch.telemetry.push(sample(100)).expect("queue");
    for k in 101..120 {
        sh.ch.telemetry.push(sample(k)).expect("queue");
    }
    sh.fan_out();
    assert_eq!(lock(&sh.telemetry).subscribers(), 0);
}

#[test]
fn recording_start_stop() {
    let sh = shared();
    let path = std::env::temp_dir().join(format!("sead-srv-{}.csv", std::process::id()));
    let _ = std::fs::remove_file(&path);
    sh.start_recording(&path).expect("start");
    assert!(
        sh.start_recording(&path).is_err(),
        "one recording at a time"
    );
    for k in 0..5 {
        sh.ch.telemetry.push(sample(k)).expect("queue");
    }
    sh.fan_out();
    assert_eq!(sh.stop_recording(), Ok(5));
    assert!(sh.stop_recording().is_err());
    assert_eq!(
        std::fs::read_to_string(&path).expect("csv").lines().count(),
        6
    );
    std::fs::remove_file(&path).expect("cleanup");
}

#[test]
fn beyond_the_slots_only_status_and_disable_are_served() {
    let sh = shared();
    let r = sh.overflow_reply(r#"{"cmd":"status"}"#);
    assert!(r.ok && r.status.is_some());
    for line in [
        r#"{"cmd":"setpoint","force_n":5}"#,
        r#"{"cmd":"enable"}"#,
        r#"{"cmd":"lease","ms":100}"#,
        "garbage",
    ] {
        let r = sh.overflow_reply(line);
        assert!(
            r.error
                .as_deref()
                .is_some_and(|e| e.starts_with("busy: all 16")),
            "{line}: {r:?}"
        );
    }
    assert!(sh.ch.commands.is_empty(), "nothing reached the loop");
    // No loop runs here: the disable line is asked, and the answer says nobody applied it.
    sh.ch
        .status
        .finished
        .store(true, std::sync::atomic::Ordering::Relaxed);
    let r = sh.overflow_reply(r#"{"cmd":"disable"}"#);
    assert!(
        r.error.as_deref().is_some_and(|e| e.contains("stopped")),
        "{r:?}"
    );
}

#[test]
fn acks_reach_the_client_that_asked() {
    use crate::control::EesoParams;
    use crate::rt::command::Target;
    let sh = Arc::new(shared());
    // A fake loop: answers every command in reverse order of arrival, echoing its setpoint in the gains.
    let fake = sh.clone();
    let lp = std::thread::spawn(move || {
        let mut got = Vec::new();
        while got.len() < 8 {
            if let Some(e) = fake.ch.commands.pop() {
                got.push(e);
            }
        }
        for e in got.iter().rev() {
            let Command::Track(Target::Setpoint(f)) = e.command else {
                panic!("{e:?}");
            };
            let g = EesoParams {
                wc: f,
                ..EesoParams::default()
            };
            fake.ch
                .acks
                .push(crate::rt::channels::Ack {
                    id: e.id,
                    result: Ok(Applied::Gains(Gains::Eeso(g))),
                    at: crate::rt::channels::AppliedAt::default(),
                    envelope: *e,
                })
                .expect("ack");
        }
    });
    let clients: Vec<_> = (1..=8)
        .map(|k| {
            let sh = sh.clone();
            std::thread::spawn(move || {
                let peer = sh.session(0).peer;
                let r = sh.submit(peer, Command::Track(Target::Setpoint(f64::from(k))));
                (k, r)
            })
        })
        .collect();
    for c in clients {
        let (k, r) = c.join().expect("client");
        let Ok(Applied::Gains(Gains::Eeso(g))) = r else {
            panic!("{r:?}");
        };
        assert_eq!(g.wc, f64::from(k), "client {k} got its own answer");
    }
    lp.join().expect("loop");
}

#[test]
fn a_status_never_shows_half_of_a_boundary() {
    use crate::io::actuator::Axis;
    use crate::rt::lease::{Expiry, LeaseState};
    let sh = Arc::new(shared());
    sh.ch.status.publish(&sample(0));
    let held = LeaseState::Held {
        holder: 7,
        pid: 1,
        ms: 200,
        deadline_ns: u64::MAX / 2,
    };
    let expired = LeaseState::Expired {
        holder: 7,
        pid: 1,
        why: Expiry::Timeout,
    };
    sh.ch
        .publish_boundary([(Axis::FIRST, State::Enabled, ModeKind::Tracking)], held);
    // The loop's side: 2000 boundaries flipping between a held lease while tracking and its expiry into
    // a disabled zero-force fallback; statuses are read until it is done.
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let writer = {
        let (sh, done) = (sh.clone(), done.clone());
        std::thread::spawn(move || {
            for k in 0..2000 {
                let (state, mode, lease) = if k % 2 == 0 {
                    (State::Enabled, ModeKind::Tracking, held)
                } else {
                    (State::Disabled, ModeKind::ZeroForce, expired)
                };
                sh.ch.publish_boundary([(Axis::FIRST, state, mode)], lease);
                // A period between boundaries, as the loop has (shorter: more boundaries per read).
                std::thread::sleep(std::time::Duration::from_micros(20));
            }
            done.store(true, Relaxed);
        })
    };
    let mut seen = [0u32; 2];
    while !done.load(Relaxed) {
        let st = sh.status();
        let view = (st.lease.state.as_str(), st.state.as_str(), st.mode.as_str());
        let axis = (st.axes[0].state.as_str(), st.axes[0].mode.as_str());
        match view {
            ("held", "enabled", "tracking") => seen[0] += 1,
            ("expired", "disabled", "zero-force") => seen[1] += 1,
            _ => panic!("half of a boundary: {view:?}"),
        }
        assert_eq!(axis, (view.1, view.2), "axis 0 from the same boundary");
    }
    writer.join().expect("writer");
    assert!(seen[0] > 0 && seen[1] > 0, "both sides read: {seen:?}");
    println!("{seen:?} reads (held, expired) during 2000 boundaries");
}
