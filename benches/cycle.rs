//! One whole control cycle's compute on recorded inputs: SYNC and RPDO encode, sensor/TPDO decode,
//! supervisor, reference, controller, command limit, telemetry push. The frames come from a recorded run of
//! the simulated SEA and are replayed by a bus that does nothing else, so the plant's cost is not counted.

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use sead::io::actuator::{ActuatorIo, Axis};
use sead::io::can::{Bus, Received};
use sead::io::can_actuators::CanActuators;
use sead::os;
use sead::rt::channels::Channels;
use sead::rt::cycle::ControlCycle;
use sead::rt::supervisor::State;
use sead::service::app;
use sead::service::config::Settings;
use sead::sim::faults::FaultsConfig;
use sead_test_support::inproc::{self, Recording, Replay};

/// Cycles recorded; the first `WARM` bring the drive up and are replayed outside the measurement.
const RECORDED: usize = 30_000;
const WARM: usize = 3_000;

/// The cycle on CANopen over `bus` (the recording or the replay), as the settings say.
fn cycle<B: Bus>(bus: B, s: &Settings) -> ControlCycle<CanActuators<B>> {
    let io = app::can_actuators(bus, s, os::now_ns).expect("actuators");
    ControlCycle::new(io, s).expect("cycle")
}

fn record() -> Vec<Vec<Received>> {
    let s = inproc::sim_settings();
    let bus = Recording::new(inproc::sim_bus(&s, FaultsConfig::default()), RECORDED);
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
    let s = inproc::sim_settings();
    let fresh = || {
        let bus = Replay::new(recorded.clone());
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
