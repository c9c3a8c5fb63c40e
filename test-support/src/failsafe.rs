//! Shared by the fail-safe tests: `Watched<A>`, an `ActuatorIo` around the real one that logs, per period,
//! what the drive reported and what was sent to it, and can panic once inside a cycle (the injected
//! RT-thread panic; test code only). Periods are SYNCs: on the embedded simulator (lockstep) one period is
//! one millisecond of the simulator's clock.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};

use sead::io::actuator::{ActuatorIo, Axis, DriveCommand, Feedback, LinkReport, Power};
use sead::io::cia402::Cia402State;
use sead::service::app::{self, AppError, Options};
use sead::service::config::Settings;
use sead::service::instance;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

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

pub use crate::process::request;

/// The daemon in this process (`app::run_with`: socket, signals, the loop on `io`) on a thread of its
/// own, the instance lock on `s`'s socket taken first; `cfg` is the file `s` was read from.
pub fn run_app<A: ActuatorIo + Send + 'static>(
    io: A,
    s: Settings,
    cfg: std::path::PathBuf,
) -> JoinHandle<Result<(), AppError>> {
    let lock = instance::acquire(&s.socket.path).expect("instance lock");
    let opts = Options {
        config: cfg,
        require_rt: false,
    };
    std::thread::spawn(move || app::run_with(io, s, &opts, lock))
}

/// Whether, within 30 s and before the daemon ended, its socket answered `status` enabled past `cycles`.
pub fn served_enabled(
    sock: &std::path::Path,
    daemon: &JoinHandle<Result<(), AppError>>,
    cycles: u64,
) -> bool {
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(30) && !daemon.is_finished() {
        if let Some(r) = request(sock, r#"{"cmd":"status"}"#)
            && r["status"]["state"] == "enabled"
            && r["status"]["cycles"].as_u64().is_some_and(|c| c > cycles)
        {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}
