//! The simulator's per-cycle path (SYNC in, plant step, sensor frame + TPDO out, RPDO in) allocates nothing.

mod alloc_count;

use sead::io::can::Bus;
use sead::io::canopen::NodeId;
use sead::io::canopen::nmt::{NmtCommand, NmtTarget, encode_nmt, encode_sync};
use sead::io::canopen::pdo::Rpdo1;
use sead::io::cia402::Command;
use sead::sim::faults::{FaultsConfig, NoiseConfig, SensorChannel, WindowConfig};
use sead::sim::{SimBus, SimParams};

#[test]
fn a_thousand_cycles_allocate_nothing() {
    let mut bus = SimBus::new(&SimParams {
        faults: FaultsConfig {
            noise_burst: Some(NoiseConfig {
                from_s: 0.0,
                to_s: None,
                channel: SensorChannel::Spring,
                amplitude: 5,
            }),
            heartbeat_loss: Some(WindowConfig {
                from_s: 0.5,
                to_s: Some(0.7),
            }),
            ..FaultsConfig::default()
        },
        ..SimParams::default()
    })
    .unwrap();
    let node = NodeId::default();
    bus.send(&encode_nmt(NmtCommand::Start, NmtTarget::All))
        .unwrap();
    let (allocations, received) = alloc_count::allocations_in(|| {
        let mut received = 0u64;
        for k in 0..1000 {
            let cmd = [
                Command::Shutdown,
                Command::SwitchOn,
                Command::EnableOperation,
            ][k.min(2)];
            let r = Rpdo1 {
                controlword: cmd.controlword(),
                target_torque: (k % 500) as i16,
            };
            bus.send(&r.encode(node)).unwrap();
            bus.send(&encode_sync()).unwrap();
            while bus.try_recv().unwrap().is_some() {
                received += 1;
            }
        }
        received
    });
    alloc_count::assert_counting();
    assert_eq!(allocations, 0);
    // Sensor frame + TPDO each cycle, plus heartbeats.
    assert!(received >= 2000, "received {received}");
}
