//! One whole control cycle's compute on recorded inputs: SYNC and RPDO encode, sensor/TPDO decode,
//! supervisor, reference, controller, command limit, telemetry push. The frames come from a recorded run of
//! the simulated SEA and are replayed by a bus that does nothing else, so the plant's cost is not counted.

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use sead::io::actuator::{ActuatorIo, Axis};
use sead::io::can::{Bus, BusError, CanFrame, Received};
use sead::io::can_actuators::CanActuators;
use sead::io::canopen::nmt::is_sync;
use sead::rt::channels::Channels;
use sead::rt::cycle::ControlCycle;
use sead::rt::os;
use sead::rt::supervisor::State;
use sead::service::app;
use sead::service::config::Settings;
use sead::service::simulated::sim_params;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;

/// Cycles recorded; the first `WARM` bring the drive up and are replayed outside the measurement.
const RECORDED: usize = 30_000;
const WARM: usize = 3_000;

/// Wraps the simulator and keeps what each cycle received (a cycle starts at each SYNC sent).
struct Recording {
    bus: SimBus,
    cycles: Vec<Vec<Received>>,
}

impl Bus for Recording {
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

/// Hands back the recorded events, cycle by cycle; sending costs nothing.
struct Replay {
    cycles: std::sync::Arc<Vec<Vec<Received>>>,
    cycle: usize,
    next: usize,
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

fn settings() -> Settings {
    Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml")
}

/// The cycle on CANopen over `bus` (the recording or the replay), as the settings say.
fn cycle<B: Bus>(bus: B, s: &Settings) -> ControlCycle<CanActuators<B>> {
    let io = app::can_actuators(bus, s, os::now_ns).expect("actuators");
    ControlCycle::new(io, s).expect("cycle")
}

fn record() -> Vec<Vec<Received>> {
    let s = settings();
    let bus = Recording {
        bus: SimBus::new(&sim_params(&s, 1, FaultsConfig::default())).expect("sim"),
        cycles: Vec::with_capacity(RECORDED),
    };
    let mut c = cycle(bus, &s);
    let ch = Channels::new(16);
    for k in 0..RECORDED as u64 {
        c.step(k * 1_000_000, false, &ch);
        while ch.telemetry.pop().is_some() {}
    }
    c.into_io().into_bus().cycles
}

fn whole_cycle(cr: &mut Criterion) {
    let recorded = std::sync::Arc::new(record());
    let s = settings();
    let fresh = || {
        let bus = Replay {
            cycles: recorded.clone(),
            cycle: 0,
            next: 0,
        };
        let mut c = cycle(bus, &s);
        let ch = Channels::new(4096);
        for k in 0..WARM as u64 {
            c.step(k * 1_000_000, false, &ch);
            while ch.telemetry.pop().is_some() {}
        }
        // The replayed start-up brought the drive up: the measured cycles run the controller.
        assert_eq!(c.state(), State::Enabled);
        assert!(c.io().feedback(Axis::FIRST).drive.torque_enabled);
        (c, ch, WARM as u64)
    };
    let (mut c, mut ch, mut k) = fresh();
    cr.bench_function("whole cycle compute (recorded inputs, EESO-MFFC)", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                if k as usize >= RECORDED {
                    (c, ch, k) = fresh();
                }
                let n = left.min(RECORDED as u64 - k);
                let t = Instant::now();
                for _ in 0..n {
                    let s = c.step(k * 1_000_000, false, &ch);
                    // The telemetry push the runner does, into a queue drained outside the timing.
                    let _ = ch.telemetry.push(s);
                    k += 1;
                }
                total += t.elapsed();
                while ch.telemetry.pop().is_some() {}
                left -= n;
            }
            total
        })
    });
}

criterion_group!(benches, whole_cycle);
criterion_main!(benches);
