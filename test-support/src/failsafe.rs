//! Shared by the fail-safe tests: `Watched<A>`, an `ActuatorIo` around the real one that logs, per period,
//! what the drive reported and what was sent to it, and can panic once inside a cycle (the injected
//! RT-thread panic; test code only). Periods are SYNCs: on the embedded simulator (lockstep) one period is
//! one millisecond of the simulator's clock.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};

use sead::io::actuator::{ActuatorIo, Axis, DriveCommand, Feedback, LinkReport, Power};
use sead::io::cia402::Cia402State;
use sead::service::config::Settings;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    /// What `begin_cycle` brought back from the drive.
    Seen {
        period: u64,
        torque_enabled: bool,
        operation_enabled: bool,
        torque_actual_nm: f64,
    },
    /// What `end_cycle` sent.
    Sent {
        period: u64,
        power: Power,
        torque_nm: f64,
    },
}

#[derive(Default)]
pub struct Log {
    pub events: Mutex<Vec<Event>>,
    /// Periods begun so far.
    pub periods: AtomicU64,
    /// The period the injected panic happened in (0: none yet).
    pub panicked_in: AtomicU64,
}

pub struct Watched<A> {
    pub inner: A,
    pub log: Arc<Log>,
    /// Panic in the first `set_command` of this period (counted from 1).
    pub panic_at: Option<u64>,
    power: Power,
    torque_nm: f64,
}

impl<A> Watched<A> {
    pub fn new(inner: A, panic_at: Option<u64>) -> (Self, Arc<Log>) {
        let log = Arc::new(Log::default());
        log.events.lock().expect("log").reserve(200_000);
        (
            Self {
                inner,
                log: log.clone(),
                panic_at,
                power: Power::Off,
                torque_nm: 0.0,
            },
            log,
        )
    }
}

impl<A: ActuatorIo> ActuatorIo for Watched<A> {
    fn axes(&self) -> usize {
        self.inner.axes()
    }

    fn begin_cycle(&mut self, now_ns: u64) -> LinkReport {
        let period = self.log.periods.fetch_add(1, Relaxed) + 1;
        let r = self.inner.begin_cycle(now_ns);
        let d = self.inner.feedback(Axis::FIRST).drive;
        self.log.events.lock().expect("log").push(Event::Seen {
            period,
            torque_enabled: d.torque_enabled,
            operation_enabled: d.state == Some(Cia402State::OperationEnabled),
            torque_actual_nm: d.torque_actual_nm,
        });
        r
    }

    fn feedback(&self, axis: Axis) -> &Feedback {
        self.inner.feedback(axis)
    }

    fn set_command(&mut self, axis: Axis, command: DriveCommand) {
        let period = self.log.periods.load(Relaxed);
        if self.panic_at == Some(period) && self.log.panicked_in.load(Relaxed) == 0 {
            self.log.panicked_in.store(period, Relaxed);
            panic!("injected panic in the cycle of period {period}");
        }
        self.power = command.power;
        self.torque_nm = command.torque_nm;
        self.inner.set_command(axis, command);
    }

    fn end_cycle(&mut self, now_ns: u64) -> LinkReport {
        self.log.events.lock().expect("log").push(Event::Sent {
            period: self.log.periods.load(Relaxed),
            power: self.power,
            torque_nm: self.torque_nm,
        });
        self.inner.end_cycle(now_ns)
    }
}

/// What happened from period `from` on: periods (after `from`) until zero torque was sent, until the drive
/// reported zero actual torque, until it reported that it no longer takes torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StopTimes {
    pub zero_torque_sent: Option<u64>,
    pub torque_actual_zero: Option<u64>,
    pub drive_off: Option<u64>,
}

impl Log {
    pub fn events(&self) -> Vec<Event> {
        self.events.lock().expect("log").clone()
    }

    /// Whether, in the `n` periods before `period`, the drive was enabled and producing torque.
    pub fn was_working_before(&self, period: u64, n: u64) -> bool {
        let ev = self.events();
        let seen: Vec<_> = ev
            .iter()
            .filter_map(|e| match *e {
                Event::Seen {
                    period: p,
                    torque_enabled,
                    operation_enabled,
                    torque_actual_nm,
                } if p + n >= period && p < period => {
                    Some(torque_enabled && operation_enabled && torque_actual_nm != 0.0)
                }
                _ => None,
            })
            .collect();
        !seen.is_empty() && seen.iter().all(|&ok| ok)
    }

    pub fn stop_times(&self, from: u64) -> StopTimes {
        let ev = self.events();
        let zero_torque_sent = ev.iter().find_map(|e| match *e {
            Event::Sent {
                period, torque_nm, ..
            } if period >= from && torque_nm == 0.0 => Some(period - from),
            _ => None,
        });
        let torque_actual_zero = ev.iter().find_map(|e| match *e {
            Event::Seen {
                period,
                torque_actual_nm,
                ..
            } if period > from && torque_actual_nm == 0.0 => Some(period - from),
            _ => None,
        });
        let drive_off = ev.iter().find_map(|e| match *e {
            Event::Seen {
                period,
                torque_enabled: false,
                operation_enabled: false,
                ..
            } if period > from => Some(period - from),
            _ => None,
        });
        StopTimes {
            zero_torque_sent,
            torque_actual_zero,
            drive_off,
        }
    }

    /// After period `from`, was any non-zero torque sent?
    pub fn torque_sent_after(&self, from: u64) -> bool {
        self.events().iter().any(|e| {
            matches!(*e, Event::Sent { period, torque_nm, .. } if period > from && torque_nm != 0.0)
        })
    }
}

/// sim.toml with its socket moved into `dir`.
pub fn sim_settings(dir: &std::path::Path) -> (Settings, std::path::PathBuf) {
    let sock = dir.join("sead.sock");
    let text = include_str!("../../config/sim.toml").replace(
        "path = \"/tmp/sead.sock\"",
        &format!("path = \"{}\"", sock.display()),
    );
    let cfg = dir.join("sim.toml");
    std::fs::write(&cfg, &text).expect("config");
    (Settings::parse(&text).expect("sim.toml"), cfg)
}

/// One request on the control socket, its reply as JSON (`None` while nobody listens).
pub fn request(sock: &std::path::Path, line: &str) -> Option<serde_json::Value> {
    use std::io::{BufRead, BufReader, Write};
    let mut s = std::os::unix::net::UnixStream::connect(sock).ok()?;
    s.set_read_timeout(Some(std::time::Duration::from_secs(5)))
        .ok()?;
    writeln!(s, "{line}").ok()?;
    let mut reply = String::new();
    BufReader::new(s).read_line(&mut reply).ok()?;
    serde_json::from_str(&reply).ok()
}
