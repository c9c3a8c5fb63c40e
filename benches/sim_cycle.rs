//! Cost of one simulated control cycle over the in-process bus: RPDO1 and SYNC in (the plant steps one
//! period), sensor frame and TPDO1 out and read back. What the daemon's embedded default adds per cycle.

use criterion::{Criterion, criterion_group, criterion_main};
use sead::io::can::Bus;
use sead::io::canopen::NodeId;
use sead::io::canopen::nmt::encode_sync;
use sead::io::canopen::pdo::Rpdo1;
use sead::io::cia402::Command;
use sead::sim::{SimBus, SimParams};
use sead_test_support::frames;
use std::hint::black_box;

fn sim_cycle(c: &mut Criterion) {
    let mut bus = SimBus::new(&SimParams::default()).unwrap();
    let node = NodeId::default();
    // Cyclic synchronous torque, or the drive ignores the target torque and the plant runs unpowered.
    frames::enable(&mut bus);
    while bus.try_recv().unwrap().is_some() {}
    let torque = Rpdo1 {
        controlword: Command::EnableOperation.controlword(),
        target_torque: 500,
    };
    bus.send(&torque.encode(node)).unwrap();
    bus.send(&encode_sync()).unwrap();
    while bus.try_recv().unwrap().is_some() {}
    assert!(
        bus.node().current_command_a() != 0.0,
        "the drive must be applying torque, or the bench measures an unpowered plant"
    );
    let mut k = 0i16;
    c.bench_function(
        "SimBus cycle (RPDO + SYNC + plant step + 2 frames back)",
        |b| {
            b.iter(|| {
                k = k.wrapping_add(1);
                let r = Rpdo1 {
                    controlword: Command::EnableOperation.controlword(),
                    target_torque: (k % 1000).abs(),
                };
                bus.send(&r.encode(node)).unwrap();
                bus.send(&encode_sync()).unwrap();
                while let Some(ev) = bus.try_recv().unwrap() {
                    black_box(ev);
                }
            })
        },
    );
}

criterion_group!(benches, sim_cycle);
criterion_main!(benches);
