//! The cyclic bus path allocates nothing: once the master runs, `handle` + `poll`, the sensor decoder and
//! encoder, the codecs, the candump writer and the in-process bus are checked with a counting allocator.

use sead_test_support::alloc as alloc_count;

#[global_allocator]
static GLOBAL: alloc_count::Counting = alloc_count::Counting;
use sead_test_support::bus as bus_support;

use bus_support::TestDrive;
use sead::io::can::{Bus, BusEvent, InProcBus, Outbox, candump};
use sead::io::canopen::master::{DriveConfig, DriveMaster};
use sead::io::canopen::nmt::{NmtState, encode_heartbeat, encode_sync};
use sead::io::canopen::pdo::Tpdo1;
use sead::io::sensor::{SHIPPED_DBC, SensorDecoder, SensorEncoder, SensorLayout};

#[test]
fn cyclic_path_does_not_allocate() {
    let cfg = DriveConfig {
        enable_on_start: true,
        ..DriveConfig::default()
    };
    let mut m = DriveMaster::new(cfg);
    let mut d = TestDrive::new(cfg.node);
    let mut now = 0u64;
    // Start-up (allocations in the scripted drive are fine here).
    for _ in 0..200 {
        let mut to_m = Vec::new();
        d.tick(now, &mut to_m);
        d.handle(&encode_sync(), &mut to_m);
        for f in to_m {
            m.handle(&BusEvent::Frame(f), now);
        }
        let mut out = Outbox::<8>::new();
        m.poll(now, &mut out);
        for f in out.frames() {
            let mut r = Vec::new();
            d.handle(f, &mut r);
            for f in r {
                m.handle(&BusEvent::Frame(f), now);
            }
        }
        now += 1_000_000;
    }
    assert!(m.status().torque_enabled);

    let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
    let params = bus_support::sensor_params();
    let mut enc = SensorEncoder::new(layout, params).unwrap();
    let mut dec = SensorDecoder::new(layout, params).unwrap();
    let (mut a, mut b) = InProcBus::pair(64);
    let mut out = Outbox::<8>::new();
    let mut line = [0u8; candump::MAX_LINE];
    let tpdo = Tpdo1 {
        statusword: 0x0237,
        torque_actual: 10,
        position_actual: 5,
    }
    .encode(cfg.node);

    let (allocations, ()) = alloc_count::allocations_in(|| {
        for i in 0..1000u32 {
            a.set_now_ns(now);
            a.send(&encode_sync()).unwrap();
            b.send(&enc.next_frame(f64::from(i) * 1e-3, 10.0, 0.1))
                .unwrap();
            b.send(&tpdo).unwrap();
            if i % 10 == 0 {
                b.send(&encode_heartbeat(cfg.node, NmtState::Operational))
                    .unwrap();
            }
            while let Ok(Some(rx)) = a.try_recv() {
                if let BusEvent::Frame(f) = rx.event
                    && dec.is_sensor_frame(&f)
                {
                    let _ = dec.decode(&f);
                } else {
                    m.handle(&rx.event, now);
                }
                let _ = candump::write_line(&mut line, now, "vcan0", &rx.event);
            }
            while let Ok(Some(_)) = b.try_recv() {}
            m.set_target_torque_nm(0.01);
            out.clear();
            m.poll(now, &mut out);
            out.flush_to(&mut a).unwrap();
            let _ = m.status();
            now += 1_000_000;
        }
    });
    alloc_count::assert_counting();
    assert_eq!(allocations, 0);
    assert_eq!(dec.stats().accepted, 1000);
    assert!(m.status().torque_enabled);
}
