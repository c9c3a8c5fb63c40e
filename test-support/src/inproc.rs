//! The daemon in-process: the real loop (`runner::run` on its own thread) over CANopen on the embedded
//! simulator, the socket's request handling (`Shared`) and the telemetry fan-out thread, as `app::run_with`
//! wires them, for the tests that judge the socket, recordings and replay without a process boundary. And
//! the two buses that record a run's received frames cycle by cycle and hand them back (CANopen over a bus
//! with no simulator behind it: the daemon's allocation test, the cycle bench).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::thread::JoinHandle;
use std::time::Duration;

use sead::io::actuator::ActuatorIo;
use sead::io::can::{Bus, BusError, CanFrame, Received};
use sead::io::can_actuators::CanActuators;
use sead::io::canopen::nmt::is_sync;
use sead::os;
use sead::rt::channels::Channels;
use sead::rt::cycle::ControlCycle;
use sead::rt::runner::{self, RunFor, RunReport};
use sead::service::app;
use sead::service::config::Settings;
use sead::service::protocol::Status;
use sead::service::server::{self, Shared};
use sead::service::simulated::sim_params;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;

/// `config/sim.toml` as the daemon reads it.
pub fn sim_settings() -> Settings {
    Settings::parse(include_str!("../../config/sim.toml")).expect("sim.toml")
}

/// The embedded simulator of axis 1 of `s`, with `faults`.
pub fn sim_bus(s: &Settings, faults: FaultsConfig) -> SimBus {
    SimBus::new(&sim_params(s, 1, faults)).expect("sim")
}

/// CANopen over the embedded simulator of axis 1 of `s` (with `faults`), on the monotonic clock.
pub fn sim_actuators(s: &Settings, faults: FaultsConfig) -> CanActuators<SimBus> {
    app::can_actuators(sim_bus(s, faults), s, os::now_ns).expect("actuators")
}

/// The control cycle of `s` over [`sim_actuators`].
pub fn sim_cycle(s: &Settings, faults: FaultsConfig) -> ControlCycle<CanActuators<SimBus>> {
    ControlCycle::new(sim_actuators(s, faults), s).expect("cycle")
}

/// What to wire besides the loop and the request handling.
#[derive(Default)]
pub struct Options {
    /// The simulator's fault schedule.
    pub faults: FaultsConfig,
    /// The actuators put their frames on the channels' tap (as `app::run_with` wires it for recordings).
    pub tap_frames: bool,
    /// The configuration text (and its file name) recordings carry.
    pub config: Option<(&'static str, String)>,
}

/// The loop, the request handling and the fan-out, running.
pub struct Daemon {
    pub settings: Settings,
    pub ch: Arc<Channels>,
    pub shared: Arc<Shared>,
    rt_thread: Option<JoinHandle<RunReport>>,
    fan_thread: Option<JoinHandle<()>>,
}

impl Daemon {
    /// The loop on `s` over the embedded simulator, the request handling and the fan-out every 2 ms.
    pub fn start(s: Settings, opts: Options) -> Self {
        let ch = Arc::new(Channels::new(s.telemetry.queue_len));
        let mut io = sim_actuators(&s, opts.faults);
        if opts.tap_frames {
            io.tap_frames(ch.frames.clone());
        }
        let mut cycle = ControlCycle::new(io, &s).expect("cycle");
        let loop_ch = ch.clone();
        let period = s.cycle.period;
        let rt_thread = std::thread::spawn(move || {
            runner::run(
                &mut cycle,
                &loop_ch,
                period,
                RunFor::UntilStopped,
                &mut || {},
            )
        });
        let shared = Arc::new(Shared::new(
            ch.clone(),
            s.first().limits,
            s.socket.clone(),
            false,
        ));
        if let Some((file, text)) = opts.config {
            shared.set_config(sead::service::mcap_messages::ConfigSource::new(
                Path::new(file),
                text,
            ));
        }
        let fan = shared.clone();
        let fan_ch = ch.clone();
        let fan_thread = std::thread::spawn(move || {
            while !fan_ch.status.finished.load(Relaxed) {
                fan.fan_out();
                std::thread::sleep(Duration::from_millis(2));
            }
        });
        Self {
            settings: s,
            ch,
            shared,
            rt_thread: Some(rt_thread),
            fan_thread: Some(fan_thread),
        }
    }

    /// Serves the control socket at `path` (bound now; the server on a thread of its own).
    pub fn serve(&self, path: &Path) {
        self.serve_on(server::bind(path, None).expect("bind"));
    }

    /// Serves the control socket `listener` was bound to (on a thread of its own).
    pub fn serve_on(&self, listener: std::os::unix::net::UnixListener) {
        let srv = self.shared.clone();
        std::thread::spawn(move || server::serve(listener, srv));
    }

    /// Polls the status (every 10 ms, at most `tries` times) until `done` holds; whether it did.
    pub fn wait_for(&self, tries: usize, done: impl Fn(&Status) -> bool) -> bool {
        for _ in 0..tries {
            if done(&self.shared.status()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        false
    }

    /// Asks the loop to stop and waits for it and the fan-out: the loop's report.
    pub fn stop(mut self) -> RunReport {
        self.ch.stop.store(true, Relaxed);
        let report = self
            .rt_thread
            .take()
            .expect("running")
            .join()
            .expect("loop thread");
        self.fan_thread
            .take()
            .expect("running")
            .join()
            .expect("fan-out thread");
        report
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        // A failed test: stop the threads rather than leave them running into the next test.
        self.ch.stop.store(true, Relaxed);
    }
}

/// Wraps a bus and keeps what each cycle received (a cycle starts at each SYNC sent).
pub struct Recording<B> {
    pub bus: B,
    pub cycles: Vec<Vec<Received>>,
}

impl<B> Recording<B> {
    /// Room for `cycles` cycles, so that recording them allocates little.
    pub fn new(bus: B, cycles: usize) -> Self {
        Self {
            bus,
            cycles: Vec::with_capacity(cycles),
        }
    }
}

impl<B: Bus> Bus for Recording<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if is_sync(frame) {
            self.cycles.push(Vec::new());
        }
        self.bus.send(frame)
    }

    fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
        let rx = self.bus.try_recv()?;
        if let (Some(r), Some(c)) = (rx, self.cycles.last_mut()) {
            c.push(r);
        }
        Ok(rx)
    }

    fn wait(&mut self, timeout: Duration) -> Result<bool, BusError> {
        self.bus.wait(timeout)
    }
}

/// Hands back a recorded run's frames, cycle by cycle; sending goes nowhere and costs nothing.
pub struct Replay {
    cycles: Arc<Vec<Vec<Received>>>,
    cycle: usize,
    next: usize,
}

impl Replay {
    pub fn new(cycles: Arc<Vec<Vec<Received>>>) -> Self {
        Self {
            cycles,
            cycle: 0,
            next: 0,
        }
    }
}

impl Bus for Replay {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if is_sync(frame) {
            self.cycle += 1;
            self.next = 0;
        }
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
        let Some(c) = self.cycle.checked_sub(1).and_then(|i| self.cycles.get(i)) else {
            return Ok(None);
        };
        let r = c.get(self.next).copied();
        self.next += 1;
        Ok(r)
    }

    fn wait(&mut self, _: Duration) -> Result<bool, BusError> {
        Ok(false)
    }
}

/// `io` putting its frames on `ch`'s tap, turned on as an MCAP recording does.
pub fn tapped<A: ActuatorIo>(mut io: A, ch: &Channels) -> A {
    io.tap_frames(ch.frames.clone());
    ch.frames.start();
    io
}

/// A clock for the collect phase that moves 50 µs per reading (the simulator answers in lockstep anyway).
pub fn ticking() -> u64 {
    use std::sync::atomic::AtomicU64;
    static T: AtomicU64 = AtomicU64::new(0);
    T.fetch_add(50_000, Relaxed)
}

/// The control cycle over the embedded simulator, stepped by hand on a 1 ms grid (collect phase on
/// [`ticking`]), the telemetry drained every cycle.
pub struct Stepped {
    pub c: ControlCycle<CanActuators<SimBus>>,
    pub ch: Channels,
    /// Cycles stepped so far.
    pub k: u64,
}

impl Stepped {
    /// `s`'s cycle over the simulator `params`, stepped until config/sim.toml's enable on start has the
    /// drive up and the configured sine running (1200 cycles).
    pub fn up(s: &Settings, params: &sead::sim::SimParams) -> Self {
        let io = app::can_actuators(SimBus::new(params).expect("sim"), s, ticking).expect("io");
        let mut r = Self {
            c: ControlCycle::new(io, s).expect("cycle"),
            ch: Channels::new(64),
            k: 0,
        };
        for _ in 0..1200 {
            r.step();
        }
        r
    }

    pub fn step(&mut self) -> sead::rt::channels::Sample {
        let s = self.c.step(self.k * 1_000_000, false, &self.ch);
        self.k += 1;
        while self.ch.telemetry.pop().is_some() {}
        s
    }
}

/// `impl Deref<Target = Stepped>` (and `DerefMut`) for a test's rig struct holding a [`Stepped`] in
/// `$field`: the rig's own helpers beside the stepped cycle's fields and `step`.
#[macro_export]
macro_rules! stepped_rig {
    ($rig:ty, $field:ident) => {
        impl std::ops::Deref for $rig {
            type Target = $crate::inproc::Stepped;
            fn deref(&self) -> &$crate::inproc::Stepped {
                &self.$field
            }
        }

        impl std::ops::DerefMut for $rig {
            fn deref_mut(&mut self) -> &mut $crate::inproc::Stepped {
                &mut self.$field
            }
        }
    };
}
