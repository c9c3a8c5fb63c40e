//! The vcan tests' rig: `sea-sim run` on vcan0 as a child process (the master's, the daemon's, the axes' and
//! the buses' tests), and the `sead` binary's configuration in the emulated guest ([`guest`]).

pub mod guest;

use std::process::Command;
use std::time::{Duration, Instant};

use sead::io::can::socketcan::SocketCanBus;
use sead::io::can::{Bus, BusEvent, CanFrame};

use crate::process::Terminated;

pub const IFACE: &str = "vcan0";
/// Generous for an emulated guest (15-20x slower than the host): it only stops a hung test.
const BOOT_BOUND: Duration = Duration::from_secs(30);

/// The simulator, stopped with SIGTERM (SIGKILL after 10 s) when dropped.
pub struct SeaSim(Terminated);

impl SeaSim {
    /// Runs `sea-sim run --iface vcan0 <extra>` and waits for its boot-up message on `bus`, opened before so
    /// that the message cannot be missed.
    pub fn start(bus: &mut SocketCanBus, extra: &[&str]) -> Self {
        Self::start_on(IFACE, bus, extra)
    }

    /// `sea-sim run --iface <iface> <extra>`, waiting for its boot-up message on `bus` (open on `iface`).
    pub fn start_on(iface: &str, bus: &mut SocketCanBus, extra: &[&str]) -> Self {
        let child = Command::new(crate::process::bin("sea-sim"))
            .args(["run", "--iface", iface])
            .args(extra)
            .spawn()
            .expect("spawn sea-sim run");
        // Owned from here: a panic below stops the child.
        let sim = Self(Terminated::new(child, Duration::from_secs(10)));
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
        self.0.kill();
    }
}
