//! Replays `tests/data/enable_run_fault_reset.log`, a candump log of the project's master and the simulated
//! drive over the in-process bus: enable → run → drive fault → fault reset → enable again. The replay feeds
//! the drive's recorded frames to a fresh master, checks every frame the master sends against the recorded
//! one, and checks the states it passes through.
//!
//! Re-record (after a change to the master or the simulator) with
//! `SEAD_RECORD=1 cargo test --test replay_enable_run_fault_reset`.

use sead_test_support::harness as sim_harness;

use core::time::Duration;

use sead::io::can::candump::{MAX_LINE, read_log, write_line};
use sead::io::can::{BusEvent, CanFrame, Outbox};
use sead::io::canopen::master::{DriveConfig, DriveFault, DriveMaster};
use sead::io::cia402::Cia402State;
use sead::sim::faults::{DriveFaultConfig, FaultsConfig};
use sead::sim::{SimBus, SimParams};
use sim_harness::Rig;

const LOG_PATH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/enable_run_fault_reset.log"
);
const IFACE: &str = "vcan0";
/// Wall-clock-looking start of the recording (2025-12-06); the master only sees differences.
const T0_NS: u64 = 1_765_000_000_000_000_000;
const MS: u64 = 1_000_000;

fn master_config() -> DriveConfig {
    DriveConfig {
        enable_on_start: true,
        ..DriveConfig::default()
    }
}

/// The operator's script, run at the start of every cycle on whichever master (recording or replay).
#[derive(Default)]
struct Operator {
    step: u8,
    since: u64,
}

impl Operator {
    /// Acts for cycle `k`; `false` once the script is over.
    fn act(&mut self, k: u64, m: &mut DriveMaster) -> bool {
        let s = m.status();
        match self.step {
            0 if s.torque_enabled => {
                m.set_target_torque_nm(0.02);
                self.step = 1;
            }
            1 if s.fault.is_some() => (self.step, self.since) = (2, k),
            2 if k - self.since >= 20 => {
                m.request_fault_reset();
                self.step = 3;
            }
            3 if s.state == Some(Cia402State::SwitchOnDisabled) && s.fault.is_none() => {
                m.request_enable();
                self.step = 4;
            }
            4 if s.torque_enabled => (self.step, self.since) = (5, k),
            5 if k - self.since >= 30 => return false,
            _ => {}
        }
        k < 2000
    }
}

fn is_master_side(f: &CanFrame) -> bool {
    matches!(f.id(), 0x000 | 0x080 | 0x201 | 0x601)
}

/// Runs the scenario against the simulator and returns the candump text.
fn record() -> String {
    let bus = SimBus::new(&SimParams {
        faults: FaultsConfig {
            drive_fault: Some(DriveFaultConfig {
                at_s: 0.1,
                code: 0x2310,
                duration_s: None,
            }),
            ..FaultsConfig::default()
        },
        ..SimParams::default()
    })
    .unwrap();
    let mut rig = Rig::new(bus, master_config());
    let mut op = Operator::default();
    let mut k = 0;
    while op.act(k, &mut rig.master) {
        k += 1;
        rig.cycle(T0_NS + k * MS, Duration::ZERO);
    }
    let mut text = String::new();
    let mut buf = [0u8; MAX_LINE];
    for t in &rig.traffic {
        let n = write_line(&mut buf, t.t_ns, IFACE, &BusEvent::Frame(t.frame)).unwrap();
        text.push_str(std::str::from_utf8(&buf[..n]).unwrap());
    }
    text
}

struct Replay {
    states: Vec<Cia402State>,
    faults: Vec<DriveFault>,
    master_frames: usize,
    cycles: u64,
}

/// Drives a fresh master from `log`, asserting it sends what was recorded.
fn replay(log: &str) -> Replay {
    let mut m = DriveMaster::new(master_config());
    let mut out: Outbox<64> = Outbox::new();
    let mut op = Operator::default();
    let mut r = Replay {
        states: Vec::new(),
        faults: Vec::new(),
        master_frames: 0,
        cycles: 0,
    };
    // What the master produced this cycle and has not yet been matched against the log.
    let mut expected: Vec<CanFrame> = Vec::new();
    let mut polled = true;
    let mut last_t = 0;
    let finish_cycle = |m: &mut DriveMaster, out: &mut Outbox<64>, polled: &mut bool, t: u64| {
        if !*polled {
            m.poll(t, out);
            assert!(
                out.is_empty(),
                "at {t} ns the master sent {:?}, the log has nothing",
                out.frames()
            );
            *polled = true;
        }
    };
    for (i, rec) in read_log(log).enumerate() {
        let rec = rec.unwrap();
        let (t, BusEvent::Frame(f)) = (rec.timestamp_ns, rec.event) else {
            panic!("line {}: the recording has no error frames", i + 1);
        };
        last_t = t;
        if f.id() == 0x080 {
            finish_cycle(&mut m, &mut out, &mut polled, t - MS);
            assert!(expected.is_empty(), "unsent master frames {expected:?}");
            assert!(op.act(r.cycles, &mut m), "the log runs past the script");
            r.cycles += 1;
            polled = false;
        } else if is_master_side(&f) {
            if !polled {
                m.poll(t, &mut out);
                expected.extend_from_slice(out.frames());
                out.clear();
                polled = true;
            }
            assert!(
                !expected.is_empty(),
                "line {}: recorded {f:?}, master sent nothing",
                i + 1
            );
            let mine = expected.remove(0);
            assert_eq!(mine, f, "line {}", i + 1);
            r.master_frames += 1;
        } else {
            m.handle(&BusEvent::Frame(f), t);
            let s = m.status();
            if let Some(st) = s.state
                && r.states.last() != Some(&st)
            {
                r.states.push(st);
            }
            if let Some(fl) = s.fault
                && r.faults.last() != Some(&fl)
            {
                r.faults.push(fl);
            }
        }
    }
    finish_cycle(&mut m, &mut out, &mut polled, last_t);
    assert!(expected.is_empty(), "unsent master frames {expected:?}");
    assert!(
        !op.act(r.cycles, &mut m),
        "the log ends before the script does"
    );
    assert!(m.status().torque_enabled, "enabled again at the end");
    r
}

#[test]
fn recorded_log_replays_through_enable_fault_reset() {
    if std::env::var_os("SEAD_RECORD").is_some() {
        std::fs::write(LOG_PATH, record()).unwrap();
    }
    let log = std::fs::read_to_string(LOG_PATH).unwrap();
    let r = replay(&log);
    use Cia402State::*;
    assert_eq!(
        r.states,
        vec![
            ReadyToSwitchOn,
            SwitchedOn,
            OperationEnabled,
            Fault,
            SwitchOnDisabled,
            ReadyToSwitchOn,
            SwitchedOn,
            OperationEnabled
        ]
    );
    assert!(
        matches!(r.faults.as_slice(), [DriveFault::Emcy(e)] if e.code == 0x2310),
        "faults {:?}",
        r.faults
    );
    // Start-up SDO traffic, NMT, and one RPDO per running cycle.
    assert!(r.master_frames as u64 > r.cycles);
}

#[test]
fn a_fresh_recording_is_deterministic_and_replays() {
    let a = record();
    assert_eq!(a, record());
    replay(&a);
}
