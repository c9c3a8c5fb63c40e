//! Replays `tests/data/bus_master_scripted.log` (a candump log of a whole enable → run → fault → reset →
//! re-enable sequence, recorded with the scripted drive of `bus_support`): the drive's frames go into a fresh
//! master at their logged times, the same operator actions happen at the same cycles, and the master must
//! send exactly the frames the log holds for it, bit for bit.

use sead::io::can::{BusEvent, CanFrame, Outbox, candump};
use sead::io::canopen::master::{DriveConfig, DriveFault, DriveMaster};
use sead::io::cia402::Cia402State;

const LOG: &str = include_str!("data/bus_master_scripted.log");
const MS: u64 = 1_000_000;
/// The master polls 100 µs after each SYNC.
const POLL_OFFSET_NS: u64 = 100_000;

/// Operator actions, by cycle (the same script recorded the log).
pub fn script(m: &mut DriveMaster, cycle: u64) {
    match cycle {
        100 => m.set_target_torque_nm(0.05),
        150 => m.set_target_torque_nm(-0.02),
        250 => m.request_fault_reset(),
        300 => m.request_enable(),
        350 => m.set_target_torque_nm(0.01),
        _ => {}
    }
}

fn from_master(f: &CanFrame) -> bool {
    matches!(f.id(), 0x000 | 0x201 | 0x601)
}

fn from_drive(f: &CanFrame) -> bool {
    matches!(f.id(), 0x081 | 0x181 | 0x581 | 0x701)
}

#[test]
fn master_reproduces_the_recorded_traffic() {
    let records: Vec<_> = candump::read_log(LOG).collect::<Result<_, _>>().unwrap();
    assert!(records.len() > 500, "log too short: {}", records.len());
    // Cycles start on whole milliseconds; the first record is the first SYNC, just after.
    let t0 = records[0].timestamp_ns / MS * MS;
    let mut m = DriveMaster::new(DriveConfig {
        enable_on_start: true,
        ..DriveConfig::default()
    });
    let mut expected = Vec::new();
    let mut produced = Vec::new();
    let mut cycle = 0u64;
    let mut saw_fault = false;
    let mut saw_enabled_after_reset = false;
    let poll = |m: &mut DriveMaster, cycle: u64, produced: &mut Vec<(u64, CanFrame)>| {
        let now = t0 + cycle * MS + POLL_OFFSET_NS;
        script(m, cycle);
        let mut out = Outbox::<8>::new();
        m.poll(now, &mut out);
        produced.extend(out.frames().iter().map(|f| (now, *f)));
    };
    for rec in &records {
        while t0 + cycle * MS + POLL_OFFSET_NS <= rec.timestamp_ns {
            poll(&mut m, cycle, &mut produced);
            let s = m.status();
            saw_fault |= matches!(s.fault, Some(DriveFault::Emcy(_)));
            saw_enabled_after_reset |= cycle > 300 && s.torque_enabled;
            cycle += 1;
        }
        let BusEvent::Frame(f) = rec.event else {
            continue;
        };
        if from_drive(&f) {
            m.handle(&rec.event, rec.timestamp_ns);
        } else if from_master(&f) {
            expected.push((rec.timestamp_ns, f));
        }
    }
    assert_eq!(produced.len(), expected.len());
    for (i, (p, e)) in produced.iter().zip(&expected).enumerate() {
        assert_eq!(p, e, "frame {i} differs");
    }
    assert!(saw_fault, "the log's fault was not seen");
    assert!(saw_enabled_after_reset, "not re-enabled after the reset");
    assert_eq!(m.status().state, Some(Cia402State::OperationEnabled));
    // The target torque after re-enabling: 0.01 Nm of 0.1 Nm rated = 100 per mille.
    let last = expected
        .iter()
        .rev()
        .find(|(_, f)| f.id() == 0x201)
        .unwrap()
        .1;
    assert_eq!(i16::from_le_bytes([last.data()[2], last.data()[3]]), 100);
}
