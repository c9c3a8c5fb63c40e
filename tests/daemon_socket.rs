//! The control socket against the real loop on the in-process simulated SEA: garbage and out-of-limit
//! requests get error replies and change nothing; valid ones apply at a cycle boundary; telemetry streams.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use sead::service::config::{GainKeys, Settings};
use sead::service::protocol::{Reply, TelemetryLine};
use sead::service::server::{self};
use sead_test_support::inproc::{Daemon, Options};
use sead_test_support::process::temp_dir;

struct Client {
    out: UnixStream,
    lines: std::io::Lines<BufReader<UnixStream>>,
}

impl Client {
    fn send(&mut self, line: &str) -> Reply {
        writeln!(self.out, "{line}").expect("write");
        let reply = self.lines.next().expect("a reply").expect("read");
        serde_json::from_str(&reply).expect("reply is JSON")
    }
}

#[test]
fn socket_requests_against_the_running_loop() {
    let s = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
    let daemon = Daemon::start(s, Options::default());
    let dir = temp_dir("sock");
    let path = dir.join("sead.sock");
    let listener = server::bind(&path, None).expect("bind");
    let mode = std::fs::metadata(&path)
        .expect("socket file")
        .permissions()
        .mode()
        & 0o777;
    assert_eq!(mode, 0o660);
    daemon.serve_on(listener);

    let stream = UnixStream::connect(&path).expect("connect");
    let mut c = Client {
        out: stream.try_clone().expect("clone"),
        lines: BufReader::new(stream).lines(),
    };
    // Wait for the drive to come up and the configured sine to run.
    let mut enabled = false;
    for _ in 0..200 {
        let st = c.send(r#"{"cmd":"status"}"#).status.expect("status");
        if st.state == "enabled" && st.cycles > 500 {
            enabled = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(enabled, "the loop enables on start with config/sim.toml");
    // Status shows the gains the loop runs from the start: config/sim.toml's [controller].
    let configured = GainKeys {
        wc: Some(10.0),
        wo: Some(200.0),
        alpha0: Some(1e6),
        ..GainKeys::default()
    };
    let st = c.send(r#"{"cmd":"status"}"#).status.expect("status");
    assert_eq!(st.gains, Some(configured), "{st:?}");
    assert_eq!(st.axes[0].gains, Some(configured), "{st:?}");
    assert_eq!(st.law.as_deref(), Some("eeso-mffc"), "{st:?}");
    assert_eq!(st.axes[0].law, st.law, "{st:?}");

    // Every line carries F̂': over each 0.1 s of the running 20 N, 0.5 Hz sine it integrates to the change
    // of the measured force.
    {
        let sub = UnixStream::connect(&path).expect("connect");
        let mut rate = Client {
            out: sub.try_clone().expect("clone"),
            lines: BufReader::new(sub).lines(),
        };
        assert!(rate.send(r#"{"cmd":"subscribe","decimation":1}"#).ok);
        let lines: Vec<TelemetryLine> = (0..1500)
            .map(|_| {
                serde_json::from_str(&rate.lines.next().expect("line").expect("read"))
                    .expect("json")
            })
            .collect();
        let mut checked = 0;
        for w in lines.chunks(100) {
            // Whole runs of consecutive cycles only (a dropped line would bias the sum).
            if w.windows(2).any(|p| p[1].cycle != p[0].cycle + 1) {
                continue;
            }
            let rise: f64 = w[1..].iter().map(|l| l.force_rate_hat * 1e-3).sum();
            let change = w[w.len() - 1].force_n - w[0].force_n;
            if change.abs() > 2.0 {
                checked += 1;
                assert!(
                    (rise - change).abs() < 0.2 * change.abs() + 0.3,
                    "∫F̂' dt {rise:.3} N vs ΔF {change:.3} N"
                );
            }
        }
        assert!(checked >= 5, "{checked} windows with the force moving");
    }

    for garbage in [
        "hello",
        "{\"cmd\":",
        "[1,2,3]",
        r#"{"cmd":"enable","please":true}"#,
        r#"{"cmd":"setpoint","force_n":9999}"#,
        r#"{"cmd":"sine","amplitude_n":100,"frequency_hz":20}"#,
        r#"{"cmd":"gains","wc":10,"wo":1}"#,
        r#"{"cmd":"gains","ki":1}"#,
        r#"{"cmd":"subscribe","decimation":0}"#,
        r#"{"cmd":"record","path":"/etc/shadow"}"#,
    ] {
        let r = c.send(garbage);
        assert!(!r.ok && r.error.is_some(), "{garbage}: {r:?}");
    }
    let r = c.send(r#"{"cmd":"reset"}"#);
    assert_eq!(r.error.as_deref(), Some("not in fault"));
    std::thread::sleep(Duration::from_millis(100));
    let st = c.send(r#"{"cmd":"status"}"#).status.expect("status");
    assert_eq!(
        (st.state.as_str(), st.mode.as_str()),
        ("enabled", "tracking")
    );
    assert!(
        st.reference_n.abs() <= 20.0 + 1e-9,
        "still the configured 20 N sine: {}",
        st.reference_n
    );

    assert!(c.send(r#"{"cmd":"setpoint","force_n":30}"#).ok);
    // The prefilter takes the reference there within a fraction of a second of loop time.
    let mut reference = 0.0;
    for _ in 0..500 {
        reference = c
            .send(r#"{"cmd":"status"}"#)
            .status
            .expect("status")
            .reference_n;
        if (reference - 30.0).abs() < 0.01 {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!((reference - 30.0).abs() < 0.01, "reference {reference}");
    assert!(c.send(r#"{"cmd":"gains","wc":12}"#).ok);
    assert!(c.send(r#"{"cmd":"mode","mode":"zero-force"}"#).ok);

    // A second client subscribes; its samples arrive at the asked decimation.
    let sub = UnixStream::connect(&path).expect("connect");
    let mut sc = Client {
        out: sub.try_clone().expect("clone"),
        lines: BufReader::new(sub).lines(),
    };
    assert!(sc.send(r#"{"cmd":"subscribe","decimation":100}"#).ok);
    let a: TelemetryLine =
        serde_json::from_str(&sc.lines.next().expect("line").expect("read")).expect("json");
    let b: TelemetryLine =
        serde_json::from_str(&sc.lines.next().expect("line").expect("read")).expect("json");
    assert_eq!(a.mode, "zero-force");
    assert!(
        (b.t_s - a.t_s - 0.1).abs() < 0.0105,
        "100 cycles apart: {} {}",
        a.t_s,
        b.t_s
    );

    // Gains: the loop applies them and the reply says what it runs now.
    let r = c.send(r#"{"cmd":"gains","wc":14}"#);
    assert_eq!(r.gains.and_then(|g| g.wc), Some(14.0), "{r:?}");
    assert_eq!(r.gains.and_then(|g| g.wo), Some(200.0), "{r:?}");
    let retuned = GainKeys {
        wc: Some(14.0),
        ..configured
    };
    let st = c.send(r#"{"cmd":"status"}"#).status.expect("status");
    assert_eq!(
        (st.gains, st.axes[0].gains),
        (Some(retuned), Some(retuned)),
        "status right after the reply shows the new gains"
    );
    let r = c.send(r#"{"cmd":"gains","wo":100000}"#);
    assert!(
        r.error.as_deref().is_some_and(|e| e.contains("wo_max")),
        "{r:?}"
    );
    let st = c.send(r#"{"cmd":"status"}"#).status.expect("status");
    assert_eq!(st.gains, Some(retuned), "a refused set changes nothing");

    // The lease: one holder owns setpoints, the others are refused, status and renew say so.
    let connect = || {
        let s = UnixStream::connect(&path).expect("connect");
        Client {
            out: s.try_clone().expect("clone"),
            lines: BufReader::new(s).lines(),
        }
    };
    let mut other = connect();
    assert!(c.send(r#"{"cmd":"lease","ms":5000}"#).ok);
    let r = other.send(r#"{"cmd":"setpoint","force_n":5}"#);
    assert!(
        r.error
            .as_deref()
            .is_some_and(|e| e.contains("held by client") && e.contains("pid")),
        "{r:?}"
    );
    assert!(!other.send(r#"{"cmd":"renew"}"#).ok);
    assert!(c.send(r#"{"cmd":"renew"}"#).ok);
    let st = other.send(r#"{"cmd":"status"}"#).status.expect("status");
    assert_eq!(st.lease.state, "held");
    assert_eq!(st.lease.holder_pid, Some(std::process::id()));
    assert!(
        st.lease.expires_in_ms.is_some_and(|ms| ms > 4000.0),
        "{st:?}"
    );
    let r = c.send(r#"{"cmd":"tare"}"#);
    assert!(
        r.error.as_deref().is_some_and(|e| e.contains("disabled")),
        "tare needs the drive disabled: {r:?}"
    );
    assert!(c.send(r#"{"cmd":"lease","ms":0}"#).ok, "released");
    assert!(other.send(r#"{"cmd":"setpoint","force_n":5}"#).ok);
    // A holder that hangs up: its lease expires into zero force at once, and stays until released.
    let mut gone = connect();
    assert!(gone.send(r#"{"cmd":"lease","ms":5000}"#).ok);
    drop(gone);
    let mut st = c.send(r#"{"cmd":"status"}"#).status.expect("status");
    for _ in 0..200 {
        if st.lease.expired {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
        st = c.send(r#"{"cmd":"status"}"#).status.expect("status");
    }
    assert_eq!(
        (st.lease.reason.as_deref(), st.mode.as_str()),
        (Some("disconnected"), "zero-force"),
        "{st:?}"
    );
    let r = other.send(r#"{"cmd":"setpoint","force_n":5}"#);
    assert!(
        r.error.as_deref().is_some_and(|e| e.contains("expired")),
        "{r:?}"
    );
    assert!(other.send(r#"{"cmd":"lease","ms":0}"#).ok);
    assert_eq!(st.clients, 3, "c, the subscriber and other hold slots");

    assert!(c.send(r#"{"cmd":"disable"}"#).ok);
    let st = c.send(r#"{"cmd":"status"}"#).status.expect("status");
    assert_eq!(st.state, "disabled");
    // With the drive disabled and the actuator at rest, tare takes the zero; status shows it.
    std::thread::sleep(Duration::from_millis(1500));
    let r = c.send(r#"{"cmd":"tare"}"#);
    let st = c.send(r#"{"cmd":"status"}"#).status.expect("status");
    println!(
        "tare over the socket: {r:?}; zero {} LSB ({:+.3} N)",
        st.spring_zero_lsb, st.force_zero_n
    );
    assert!(r.ok, "{r:?}");
    assert!(
        st.force_zero_n != 0.0 && st.spring_zero_lsb != 2048.0,
        "{st:?}"
    );
    let report = daemon.stop();
    assert!(report.stopped_safely);
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
