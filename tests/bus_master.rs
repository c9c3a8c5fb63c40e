//! The DriveMaster against a scripted CiA 402 drive, in lockstep at 1 ms: start-up to operation enabled in
//! CST mode, torque commands, drive fault and reset, quick stop, heartbeat loss, enable timeout, start-up
//! failures, verify mode.

use sead_test_support::bus as bus_support;

use bus_support::TestDrive;
use sead::io::can::{BusEvent, CanErrorKind, CanFrame, Outbox};
use sead::io::canopen::NodeId;
use sead::io::canopen::master::{DriveConfig, DriveFault, DriveMaster, MasterPhase, PdoSetup};
use sead::io::canopen::nmt::{NmtState, encode_sync};
use sead::io::canopen::sdo::{ObjAddr, SdoAbort};
use sead::io::canopen::sdo_client::SdoError;
use sead::io::cia402::Cia402State;

const MS: u64 = 1_000_000;

struct Rig {
    m: DriveMaster,
    d: TestDrive,
    now: u64,
    /// Every frame the master sent.
    sent: Vec<CanFrame>,
}

impl Rig {
    fn new(cfg: DriveConfig) -> Self {
        Self {
            d: TestDrive::new(cfg.node),
            m: DriveMaster::new(cfg),
            now: 0,
            sent: Vec::new(),
        }
    }

    fn deliver(&mut self, frames: Vec<CanFrame>) {
        for f in frames {
            self.m.handle(&BusEvent::Frame(f), self.now);
        }
    }

    /// One 1 ms cycle: heartbeat, SYNC → TPDO, master poll, the drive answers.
    fn cycle(&mut self) {
        let mut to_master = Vec::new();
        self.d.tick(self.now, &mut to_master);
        self.d.handle(&encode_sync(), &mut to_master);
        self.deliver(to_master);
        let mut out = Outbox::<8>::new();
        self.m.poll(self.now, &mut out);
        for f in out.frames() {
            self.sent.push(*f);
            let mut resp = Vec::new();
            self.d.handle(f, &mut resp);
            self.deliver(resp);
        }
        self.now += MS;
    }

    fn run(&mut self, cycles: usize) {
        for _ in 0..cycles {
            self.cycle();
        }
    }

    /// Cycles until `pred` holds; the number of cycles it took.
    fn until(&mut self, max: usize, pred: impl Fn(&Self) -> bool) -> Option<usize> {
        (0..max).find(|_| {
            self.cycle();
            pred(self)
        })
    }

    fn enabled(cfg: DriveConfig) -> Self {
        let mut r = Self::new(DriveConfig {
            enable_on_start: true,
            ..cfg
        });
        let n = r.until(500, |r| r.m.status().torque_enabled);
        assert!(n.is_some(), "never enabled: {:?}", r.m.status());
        r
    }
}

fn od_u32(d: &TestDrive, index: u16, sub: u8) -> u32 {
    let v = &d.od[&(index, sub)];
    let mut b = [0u8; 4];
    b[..v.len()].copy_from_slice(v);
    u32::from_le_bytes(b)
}

#[test]
fn starts_up_into_cst_and_commands_torque() {
    let mut r = Rig::enabled(DriveConfig::default());
    // The NMT state comes with the next heartbeat (50 ms period).
    r.run(60);
    let s = r.m.status();
    assert_eq!(s.phase, MasterPhase::Running);
    assert_eq!(s.state, Some(Cia402State::OperationEnabled));
    assert_eq!(s.nmt, Some(NmtState::Operational));
    assert_eq!(s.rated_torque_nm, Some(0.1));
    assert!(s.heartbeat_alive && s.fault.is_none());
    // The drive got the mapping, mode and heartbeat the brief fixes.
    assert_eq!(od_u32(&r.d, 0x6060, 0), 10);
    assert_eq!(od_u32(&r.d, 0x1017, 0), 50);
    assert_eq!(od_u32(&r.d, 0x1A00, 0), 3);
    assert_eq!(od_u32(&r.d, 0x1A00, 1), 0x6041_0010);
    assert_eq!(od_u32(&r.d, 0x1A00, 2), 0x6077_0010);
    assert_eq!(od_u32(&r.d, 0x1A00, 3), 0x6064_0020);
    assert_eq!(od_u32(&r.d, 0x1600, 1), 0x6040_0010);
    assert_eq!(od_u32(&r.d, 0x1600, 2), 0x6071_0010);
    assert_eq!(od_u32(&r.d, 0x1400, 1), 0x201);
    assert_eq!(od_u32(&r.d, 0x1800, 1), 0x181);
    assert_eq!(od_u32(&r.d, 0x1800, 2), 1);
    // NMT pre-op first, NMT start before any RPDO.
    assert_eq!(r.sent[0].data(), &[0x80, 1]);
    let start = r
        .sent
        .iter()
        .position(|f| f.id() == 0 && f.data() == [1, 1])
        .unwrap();
    let first_rpdo = r.sent.iter().position(|f| f.id() == 0x201).unwrap();
    assert!(start < first_rpdo);
    // The controlwords of the enable sequence, in order.
    let cws: Vec<u16> = r
        .sent
        .iter()
        .filter(|f| f.id() == 0x201)
        .map(|f| u16::from_le_bytes([f.data()[0], f.data()[1]]))
        .collect();
    let mut steps = cws.clone();
    steps.dedup();
    assert_eq!(steps, vec![0x06, 0x07, 0x0F]);

    r.m.set_target_torque_nm(0.025);
    r.run(2);
    assert_eq!(r.d.target_torque, 250);
    assert!((r.m.status().torque_actual_nm - 0.025).abs() < 1e-9);
    r.m.set_target_torque_nm(f64::NAN);
    r.run(2);
    assert_eq!(r.d.target_torque, 0);
    r.m.set_target_torque_nm(1e6);
    r.run(2);
    assert_eq!(r.d.target_torque, i16::MAX);
}

#[test]
fn drive_fault_zeroes_torque_and_resets_on_a_rising_edge() {
    let mut r = Rig::enabled(DriveConfig::default());
    r.m.set_target_torque_nm(0.05);
    r.run(2);
    assert_eq!(r.d.target_torque, 500);
    let mut emcy = Vec::new();
    r.d.inject_fault(0x2310, &mut emcy);
    r.deliver(emcy);
    r.run(2);
    let s = r.m.status();
    assert!(matches!(s.fault, Some(DriveFault::Emcy(e)) if e.code == 0x2310));
    assert_eq!(s.state, Some(Cia402State::Fault));
    assert!(!s.torque_enabled);
    let last = r.sent.last().unwrap();
    assert_eq!(
        &last.data()[2..4],
        &[0, 0],
        "torque must be zero after a fault"
    );

    r.m.request_fault_reset();
    let n = r.until(20, |r| {
        r.m.status().state == Some(Cia402State::SwitchOnDisabled)
    });
    assert!(n.is_some());
    assert_eq!(r.m.status().fault, None);
    // Bit 7 went high exactly once during the reset.
    let highs = r
        .sent
        .windows(2)
        .filter(|w| w[0].id() == 0x201 && w[1].id() == 0x201)
        .filter(|w| w[0].data()[0] & 0x80 == 0 && w[1].data()[0] & 0x80 != 0)
        .count();
    assert_eq!(highs, 1);
    // It stays disabled until asked.
    r.run(10);
    assert_eq!(r.m.status().state, Some(Cia402State::SwitchOnDisabled));
    r.m.request_enable();
    assert!(r.until(20, |r| r.m.status().torque_enabled).is_some());
}

#[test]
fn quick_stop_and_disable() {
    let mut r = Rig::enabled(DriveConfig::default());
    r.m.set_target_torque_nm(0.05);
    r.m.quick_stop();
    r.run(3);
    assert_eq!(r.m.status().state, Some(Cia402State::QuickStopActive));
    assert_eq!(r.d.target_torque, 0);
    r.m.request_enable();
    assert!(r.until(20, |r| r.m.status().torque_enabled).is_some());
    r.m.request_disable();
    r.run(3);
    assert_eq!(r.m.status().state, Some(Cia402State::ReadyToSwitchOn));
    assert!(!r.m.status().torque_enabled);
}

#[test]
fn heartbeat_loss_is_detected_within_its_timeout() {
    let cfg = DriveConfig::default();
    let mut r = Rig::enabled(cfg);
    r.d.heartbeat_on = false;
    let n = r.until(1000, |r| r.m.status().fault.is_some()).unwrap();
    let s = r.m.status();
    assert_eq!(s.fault, Some(DriveFault::HeartbeatLost));
    assert!(!s.heartbeat_alive && !s.torque_enabled);
    // The last heartbeat came at most one producer period before `lost_at`.
    let detected_after = n as u64 * MS;
    let limit = cfg.heartbeat_timeout_ns + 2 * MS;
    assert!(detected_after <= limit, "{detected_after} > {limit}");
    assert!(
        detected_after + u64::from(cfg.heartbeat_producer_ms) * MS >= cfg.heartbeat_timeout_ns,
        "fired early"
    );
    // Torque is zero and the drive is taken out of operation enabled.
    r.run(3);
    assert_eq!(r.d.state, Cia402State::ReadyToSwitchOn);
    // Reset while still silent: re-latched at once.
    r.m.request_fault_reset();
    r.run(1);
    assert_eq!(r.m.status().fault, Some(DriveFault::HeartbeatLost));
    r.d.heartbeat_on = true;
    r.run(60);
    r.m.request_fault_reset();
    r.run(2);
    assert_eq!(r.m.status().fault, None);
}

#[test]
fn drive_leaving_operational_is_a_fault() {
    let mut r = Rig::enabled(DriveConfig::default());
    r.run(60);
    r.d.nmt = NmtState::PreOperational;
    assert!(r.until(100, |r| r.m.status().fault.is_some()).is_some());
    assert_eq!(
        r.m.status().fault,
        Some(DriveFault::NmtChanged(NmtState::PreOperational))
    );
    // A reboot right after start-up is caught too.
    let mut r = Rig::enabled(DriveConfig::default());
    r.deliver(vec![sead::io::canopen::nmt::encode_heartbeat(
        NodeId::default(),
        NmtState::BootUp,
    )]);
    assert_eq!(r.m.status().fault, Some(DriveFault::Rebooted));
}

#[test]
fn enable_step_that_never_happens_times_out() {
    let mut r = Rig::new(DriveConfig {
        enable_on_start: true,
        ..DriveConfig::default()
    });
    r.d.stuck_in = Some(Cia402State::ReadyToSwitchOn);
    assert!(r.until(1000, |r| r.m.status().fault.is_some()).is_some());
    assert_eq!(
        r.m.status().fault,
        Some(DriveFault::EnableTimeout(Cia402State::ReadyToSwitchOn))
    );
}

#[test]
fn startup_failures_are_typed_and_restartable() {
    let mut r = Rig::new(DriveConfig::default());
    r.d.od.remove(&(0x6076, 0));
    assert!(
        r.until(500, |r| r.m.status().phase == MasterPhase::Failed)
            .is_some()
    );
    assert_eq!(
        r.m.status().fault,
        Some(DriveFault::Sdo(SdoError::Aborted {
            addr: ObjAddr::new(0x6076, 0),
            abort: SdoAbort::NoSuchObject
        }))
    );
    r.d.od.insert((0x6076, 0), 200u32.to_le_bytes().to_vec());
    r.m.request_fault_reset();
    assert!(
        r.until(500, |r| r.m.status().phase == MasterPhase::Running)
            .is_some()
    );
    assert_eq!(r.m.status().rated_torque_nm, Some(0.2));

    let mut r = Rig::new(DriveConfig::default());
    r.d.sdo_mute = true;
    assert!(
        r.until(500, |r| r.m.status().phase == MasterPhase::Failed)
            .is_some()
    );
    assert_eq!(
        r.m.status().fault,
        Some(DriveFault::Sdo(SdoError::Timeout {
            addr: ObjAddr::new(0x1000, 0)
        }))
    );

    let mut r = Rig::new(DriveConfig::default());
    r.d.od
        .insert((0x1000, 0), 0x0000_0191u32.to_le_bytes().to_vec());
    assert!(
        r.until(500, |r| r.m.status().phase == MasterPhase::Failed)
            .is_some()
    );
    assert_eq!(r.m.status().fault, Some(DriveFault::NotCia402(0x191)));
}

#[test]
fn verify_mode_checks_without_writing() {
    // An unconfigured drive fails verification at the first mapped value.
    let mut r = Rig::new(DriveConfig {
        pdo_setup: PdoSetup::Verify,
        ..DriveConfig::default()
    });
    assert!(
        r.until(500, |r| r.m.status().phase == MasterPhase::Failed)
            .is_some()
    );
    assert_eq!(
        r.m.status().fault,
        Some(DriveFault::Mismatch {
            addr: ObjAddr::new(0x1400, 2),
            expected: 1,
            got: 0xFF
        })
    );
    // A drive configured by a first run passes.
    let first = Rig::enabled(DriveConfig::default());
    let mut r = Rig::new(DriveConfig {
        pdo_setup: PdoSetup::Verify,
        enable_on_start: true,
        ..DriveConfig::default()
    });
    r.d.od = first.d.od.clone();
    let writes_before = r.sent.len();
    assert!(r.until(500, |r| r.m.status().torque_enabled).is_some());
    assert_eq!(writes_before, 0);
    let pdo_writes = r
        .sent
        .iter()
        .filter(|f| f.id() == 0x601 && f.data()[0] & 0xE0 == 0x20)
        .filter(|f| {
            matches!(
                u16::from_le_bytes([f.data()[1], f.data()[2]]),
                0x1400 | 0x1600 | 0x1800 | 0x1A00
            )
        })
        .count();
    assert_eq!(pdo_writes, 0);
}

#[test]
fn bus_off_is_a_fault_and_warnings_are_counted() {
    let mut r = Rig::enabled(DriveConfig::default());
    r.m.handle(&BusEvent::Error(CanErrorKind::ErrorPassive), r.now);
    assert_eq!(r.m.status().bus_warnings, 1);
    assert!(r.m.status().fault.is_none());
    r.m.handle(&BusEvent::Error(CanErrorKind::BusOff), r.now);
    assert_eq!(
        r.m.status().fault,
        Some(DriveFault::Bus(CanErrorKind::BusOff))
    );
    r.run(2);
    assert!(!r.m.status().torque_enabled);
}

#[test]
fn other_node_ids_work() {
    let node = NodeId::new(5).unwrap();
    let r = Rig::enabled(DriveConfig {
        node,
        ..DriveConfig::default()
    });
    assert!(r.sent.iter().any(|f| f.id() == 0x605));
    assert!(r.sent.iter().any(|f| f.id() == 0x205));
    assert_eq!(od_u32(&r.d, 0x1800, 1), 0x185);
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    fn event() -> impl Strategy<Value = BusEvent> {
        // Biased towards the drive's own ids so that the running master's paths are hit.
        let id = prop_oneof![
            Just(0x181u32),
            Just(0x081),
            Just(0x701),
            Just(0x581),
            Just(0x000),
            0u32..0x800
        ];
        prop_oneof![
            8 => (id, proptest::collection::vec(any::<u8>(), 0..=8))
                .prop_map(|(id, d)| BusEvent::Frame(CanFrame::new(id, &d).unwrap())),
            1 => Just(BusEvent::Error(CanErrorKind::ErrorPassive)),
            1 => Just(BusEvent::Error(CanErrorKind::BusOff)),
        ]
    }

    proptest! {
        #![proptest_config(Config { cases: 128, rng_seed: RngSeed::Fixed(7), failure_persistence: None, ..Config::default() })]

        #[test]
        fn running_master_never_sends_torque_unless_enabled(
            events in proptest::collection::vec(event(), 1..100),
            torque in -0.2f64..0.2,
        ) {
            let mut r = Rig::enabled(DriveConfig::default());
            r.m.set_target_torque_nm(torque);
            for ev in events {
                r.m.handle(&ev, r.now);
                let before = r.sent.len();
                r.cycle();
                let enabled = r.m.status().torque_enabled;
                for f in &r.sent[before..] {
                    if f.id() == 0x201 && !enabled {
                        prop_assert_eq!(&f.data()[2..4], &[0u8, 0][..]);
                    }
                }
            }
        }
    }
}

#[test]
fn config_validation() {
    use sead::io::canopen::master::DriveConfigError;
    assert_eq!(DriveConfig::default().validate(), Ok(()));
    let c = DriveConfig {
        heartbeat_timeout_ns: 50 * MS,
        ..DriveConfig::default()
    };
    assert!(matches!(
        c.validate(),
        Err(DriveConfigError::HeartbeatTimeoutTooShort { .. })
    ));
    let c = DriveConfig {
        heartbeat_producer_ms: 0,
        ..DriveConfig::default()
    };
    assert_eq!(c.validate(), Err(DriveConfigError::NoHeartbeat));
    let c = DriveConfig {
        sdo_timeout_ns: 0,
        ..DriveConfig::default()
    };
    assert_eq!(c.validate(), Err(DriveConfigError::ZeroTimeout("SDO")));
    use sead::io::canopen::master::{OnMasterLoss, Supervision};
    let sup = Supervision {
        master_node: NodeId::new(0x7F).unwrap(),
        heartbeat_period_ns: 10 * MS,
        consumer_timeout_ms: 50,
        on_loss: OnMasterLoss::QuickStop,
        torque_slope_permille_per_s: 15_000,
        max_torque_permille: 1500,
        max_current_permille: 1500,
    };
    assert_eq!(sup.consumer_entry(), 0x007F_0032);
    let with = |s: Supervision| DriveConfig {
        supervision: Some(s),
        ..DriveConfig::default()
    };
    assert_eq!(with(sup).validate(), Ok(()));
    assert_eq!(
        with(Supervision {
            master_node: NodeId::default(),
            ..sup
        })
        .validate(),
        Err(DriveConfigError::MasterIsDrive(1))
    );
    assert_eq!(
        with(Supervision {
            heartbeat_period_ns: 30 * MS,
            ..sup
        })
        .validate(),
        Err(DriveConfigError::MasterHeartbeat { timeout_ms: 50 })
    );
}

#[test]
fn emcy_without_a_drive_fault_clears_on_reset() {
    let mut r = Rig::enabled(DriveConfig::default());
    r.deliver(vec![
        sead::io::canopen::emcy::Emcy {
            code: 0x4210,
            register: 0x08,
            manufacturer: [0; 5],
        }
        .encode(NodeId::default()),
    ]);
    assert!(matches!(r.m.status().fault, Some(DriveFault::Emcy(e)) if e.code == 0x4210));
    r.run(3);
    assert!(!r.m.status().torque_enabled);
    // The drive never faulted; the reset clears the latch at once, whenever in the cycle it comes.
    r.m.request_fault_reset();
    assert_eq!(r.m.status().fault, None);
    r.m.request_enable();
    assert!(r.until(20, |r| r.m.status().torque_enabled).is_some());
}
