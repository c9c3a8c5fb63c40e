//! The vcan tests' rig: `sea-sim run` on vcan0 as a child process (the master's, the daemon's, the axes' and
//! the buses' tests), and the `sead` binary's configuration in the emulated guest ([`guest`]).

pub mod guest;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sead::io::can::socketcan::SocketCanBus;
use sead::io::can::{Bus, BusEvent, CanFrame};

use crate::process::Terminated;

pub const IFACE: &str = "vcan0";
/// Generous for an emulated guest (15-20x slower than the host): it only stops a hung test.
const BOOT_BOUND: Duration = Duration::from_secs(30);

/// The simulator, stopped with SIGTERM (SIGKILL after 10 s) when dropped. Its log (stderr, colourless) is
/// kept line by line for the test and echoed to the test's stderr.
pub struct SeaSim {
    process: Terminated,
    log: Arc<Mutex<Vec<String>>>,
}

impl SeaSim {
    /// Runs `sea-sim run --iface vcan0 <extra>` and waits for its boot-up message on `bus`, opened before so
    /// that the message cannot be missed.
    pub fn start(bus: &mut SocketCanBus, extra: &[&str]) -> Self {
        Self::start_on(IFACE, bus, extra)
    }

    /// `sea-sim run --iface <iface> <extra>`, waiting for its boot-up message on `bus` (open on `iface`).
    pub fn start_on(iface: &str, bus: &mut SocketCanBus, extra: &[&str]) -> Self {
        let mut child = Command::new(crate::process::bin("sea-sim"))
            .args(["run", "--iface", iface])
            .args(extra)
            .env("NO_COLOR", "1")
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn sea-sim run");
        let stderr = child.stderr.take().expect("piped stderr");
        // Owned from here: a panic below stops the child.
        let sim = Self {
            process: Terminated::new(child, Duration::from_secs(10)),
            log: Arc::new(Mutex::new(Vec::new())),
        };
        let sink = Arc::clone(&sim.log);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                eprintln!("sea-sim: {line}");
                sink.lock().expect("log").push(strip_ansi(&line));
            }
        });
        let boot = BusEvent::Frame(CanFrame::new(0x701, &[0]).expect("frame"));
        let t = Instant::now();
        while t.elapsed() < BOOT_BOUND {
            if bus.wait(Duration::from_millis(100)).expect("wait")
                && let Some(r) = bus.try_recv().expect("recv")
                && r.event == boot
            {
                return sim;
            }
        }
        panic!("no boot-up message from sea-sim within {BOOT_BOUND:?}");
    }

    /// SIGKILL now: the simulator vanishes from the bus mid-run.
    pub fn kill(&mut self) {
        self.process.kill();
    }

    /// SIGTERM (SIGKILL after 10 s), and its whole log.
    pub fn stop(self) -> Vec<String> {
        let log = Arc::clone(&self.log);
        drop(self);
        // The reader thread ends at EOF; give it a moment to take the last lines.
        std::thread::sleep(Duration::from_millis(200));
        log.lock().expect("log").clone()
    }
}

/// `s` without ANSI escape sequences.
pub fn strip_ansi(s: &str) -> String {
    let mut out = String::new();
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}
