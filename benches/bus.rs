//! The per-cycle bus work of the 1 kHz loop: sensor-frame decode, TPDO1 into the running master, the master's
//! cyclic poll (RPDO1), the SDO codec, and one candump line.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};

use sead::io::can::{BusEvent, CanFrame, Outbox, candump};
use sead::io::canopen::master::{DriveConfig, DriveMaster, MasterPhase};
use sead::io::canopen::nmt::{NmtState, encode_heartbeat, encode_sync};
use sead::io::canopen::pdo::Tpdo1;
use sead::io::canopen::sdo::{ObjAddr, SdoRequest, SdoResponse};
use sead::io::canopen::{NodeId, cob};
use sead::io::sensor::{RawSample, SHIPPED_DBC, SensorDecoder, SensorLayout};

use sead_test_support::bus as bus_support;

/// A master driven through start-up by answering its SDO requests with bare acknowledgements.
fn running_master() -> DriveMaster {
    let node = NodeId::default();
    let mut m = DriveMaster::new(DriveConfig::default());
    let mut now = 0;
    for _ in 0..100 {
        let mut out = Outbox::<8>::new();
        m.poll(now, &mut out);
        for f in out.frames() {
            if f.id() != node.cob_id(cob::SDO_RX) {
                continue;
            }
            let Ok(req) = SdoRequest::from_bytes(f.data()) else {
                continue;
            };
            let resp = match req {
                SdoRequest::InitiateDownload { addr, .. } => SdoResponse::InitiateDownload { addr },
                SdoRequest::InitiateUpload { addr } => {
                    let value: u32 = match addr.index {
                        0x1000 => 0x0002_0192,
                        0x6061 => 10,
                        0x6076 => 100,
                        _ => 0,
                    };
                    let init = sead::io::canopen::sdo::Initiate::Expedited(
                        sead::io::canopen::sdo::Expedited::new(&value.to_le_bytes()).unwrap(),
                    );
                    SdoResponse::InitiateUpload { addr, init }
                }
                _ => continue,
            };
            m.handle(&BusEvent::Frame(resp.to_frame(node)), now);
        }
        now += 1_000_000;
    }
    m.handle(
        &BusEvent::Frame(encode_heartbeat(node, NmtState::Operational)),
        now,
    );
    m.request_enable();
    assert_eq!(m.status().phase, MasterPhase::Running, "{:?}", m.status());
    m
}

fn benches(c: &mut Criterion) {
    let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
    let mut dec = SensorDecoder::new(layout, bus_support::sensor_params()).unwrap();
    let mut counter = 0u8;
    c.bench_function("sensor_decode", |b| {
        b.iter(|| {
            counter = counter.wrapping_add(1);
            let f = layout.encode(
                0x120,
                &RawSample {
                    encoder_counts: 1234,
                    spring_adc: 2000,
                    joint_adc: 1000,
                    counter,
                },
            );
            black_box(dec.decode(black_box(&f)))
        })
    });

    let mut m = running_master();
    let tpdo = Tpdo1 {
        statusword: 0x0237,
        torque_actual: 100,
        position_actual: 42,
    }
    .encode(NodeId::default());
    let mut now = 1_000_000_000u64;
    let mut out = Outbox::<8>::new();
    c.bench_function("master_tpdo_and_poll", |b| {
        b.iter(|| {
            now += 1_000_000;
            m.handle(black_box(&BusEvent::Frame(tpdo)), now);
            m.set_target_torque_nm(0.01);
            out.clear();
            m.poll(now, &mut out);
            black_box(out.frames().len())
        })
    });

    let req = SdoRequest::InitiateUpload {
        addr: ObjAddr::new(0x6061, 0),
    };
    c.bench_function("sdo_codec_round_trip", |b| {
        b.iter(|| black_box(SdoRequest::from_bytes(&black_box(req).to_bytes())))
    });

    let sync = BusEvent::Frame(encode_sync());
    let frame = BusEvent::Frame(CanFrame::new(0x181, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap());
    let mut line = [0u8; candump::MAX_LINE];
    c.bench_function("candump_write_line", |b| {
        b.iter(|| {
            let _ = black_box(candump::write_line(
                &mut line,
                1_700_000_000_123_456_000,
                "can0",
                black_box(&frame),
            ));
            black_box(candump::write_line(
                &mut line,
                1_700_000_000_123_456_000,
                "can0",
                black_box(&sync),
            ))
        })
    });
}

criterion_group!(bus, benches);
criterion_main!(bus);
