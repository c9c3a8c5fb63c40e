//! The simulator's per-cycle path (SYNC in, plant step, sensor frame + TPDO out, RPDO in) allocates nothing.

use sead_test_support::alloc as alloc_count;

#[global_allocator]
static GLOBAL: alloc_count::Counting = alloc_count::Counting;

use sead::io::can::Bus;
use sead::io::canopen::NodeId;
use sead::io::canopen::nmt::{NmtCommand, NmtTarget, encode_nmt, encode_sync};
use sead::io::canopen::pdo::Rpdo1;
use sead::io::cia402::Command;
use sead::sim::faults::{FaultsConfig, NoiseConfig, SensorChannel, WindowConfig};
use sead::sim::{SimBus, SimParams};

/// The allocation counter is one global: the tests of this binary count one at a time.
static COUNTING: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn a_thousand_cycles_allocate_nothing() {
    let _one_at_a_time = COUNTING.lock().unwrap_or_else(|e| e.into_inner());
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

#[test]
fn supervision_reactions_and_lifecycle_faults_allocate_nothing() {
    let _one_at_a_time = COUNTING.lock().unwrap_or_else(|e| e.into_inner());
    use core::time::Duration;
    use sead::io::can::CanFrame;
    use sead::io::canopen::nmt::{NmtState, encode_heartbeat};
    use sead::sim::faults::RebootConfig;
    let w = |from_s, to_s| Some(WindowConfig { from_s, to_s });
    let mut bus = SimBus::new(&SimParams {
        faults: FaultsConfig {
            quick_stop: w(0.05, Some(0.06)),
            sto: w(0.1, Some(0.11)),
            tpdo_stop: w(0.15, Some(0.2)),
            sensor_reboot: Some(RebootConfig {
                at_s: 0.25,
                down_s: 0.01,
            }),
            bus_off: w(0.3, Some(0.32)),
            drive_reboot: Some(RebootConfig {
                at_s: 0.6,
                down_s: 0.01,
            }),
            ..FaultsConfig::default()
        },
        ..SimParams::default()
    })
    .unwrap();
    let node = NodeId::default();
    let master = encode_heartbeat(NodeId::new(0x7F).unwrap(), NmtState::Operational);
    // Expedited downloads: 0x6060 = 10 (CST), 0x6007 = 3 (quick stop), 0x1016:1 = 0x7F, 20 ms.
    let sdo = [
        CanFrame::new(0x601, &[0x2F, 0x60, 0x60, 0, 10, 0, 0, 0]).unwrap(),
        CanFrame::new(0x601, &[0x2B, 0x07, 0x60, 0, 3, 0, 0, 0]).unwrap(),
        CanFrame::new(0x601, &[0x23, 0x16, 0x10, 1, 20, 0, 0x7F, 0]).unwrap(),
    ];
    let (allocations, (received, timeouts)) = alloc_count::allocations_in(|| {
        let mut received = 0u64;
        let mut drain = |bus: &mut SimBus| {
            while bus.try_recv().unwrap().is_some() {
                received += 1;
            }
        };
        for round in 0..2 {
            for f in &sdo {
                bus.send(f).unwrap();
            }
            bus.send(&encode_nmt(NmtCommand::Start, NmtTarget::All))
                .unwrap();
            for k in 0..400 {
                let cmd = [
                    Command::Shutdown,
                    Command::SwitchOn,
                    Command::EnableOperation,
                ][(k % 100).min(2)];
                if k % 10 == 0 {
                    bus.send(&master).unwrap();
                }
                let r = Rpdo1 {
                    controlword: cmd.controlword(),
                    target_torque: 800,
                };
                bus.send(&r.encode(node)).unwrap();
                bus.send(&encode_sync()).unwrap();
                drain(&mut bus);
            }
            // The master falls silent: consumer timeout, quick-stop ramp on the node's clock.
            for _ in 0..100 {
                bus.advance(Duration::from_millis(1));
                drain(&mut bus);
            }
            assert!(round > 0 || bus.node().master_lost());
        }
        (received, bus.node().stats().consumer_timeouts)
    });
    alloc_count::assert_counting();
    assert_eq!(allocations, 0);
    assert!(received >= 1000, "received {received}");
    assert!(timeouts >= 2, "{timeouts} consumer timeouts");
    assert!(bus.node().stats().unsynced_steps > 0);
}
