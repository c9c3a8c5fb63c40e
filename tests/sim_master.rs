//! The project's CANopen master against the simulated drive over the in-process bus: the vcan scenarios
//! (tests/vcan/can.rs), runnable everywhere and deterministic (lockstep, simulated time).

use sead_test_support::harness as sim_harness;

use core::time::Duration;

use sead::io::can::CanErrorKind;
use sead::io::canopen::master::{DriveConfig, DriveFault, MasterPhase};
use sead::io::canopen::sdo::{ObjAddr, SdoAbort};
use sead::io::canopen::sdo_client::{SdoDone, SdoError};
use sead::io::cia402::Cia402State;
use sead::sim::faults::{
    DriveFaultConfig, ErrorFramesConfig, ErrorKindConfig, FaultsConfig, WindowConfig,
};
use sead::sim::{SimBus, SimParams};
use sim_harness::Rig;

const MS: u64 = 1_000_000;

fn rig(faults: FaultsConfig) -> Rig<SimBus> {
    let bus = SimBus::new(&SimParams {
        faults,
        ..SimParams::default()
    })
    .unwrap();
    let cfg = DriveConfig {
        enable_on_start: true,
        ..DriveConfig::default()
    };
    Rig::new(bus, cfg)
}

/// Cycles at 1 kHz of simulated time until `done` or `max` cycles; returns the time it became true.
fn run_until(r: &mut Rig<SimBus>, max: u64, done: impl Fn(&Rig<SimBus>) -> bool) -> Option<u64> {
    for _ in 0..max {
        let now = (r.syncs + 1) * MS;
        r.cycle(now, Duration::ZERO);
        if done(r) {
            return Some(now);
        }
    }
    None
}

fn enabled(r: &Rig<SimBus>) -> bool {
    r.master.status().torque_enabled
}

#[test]
fn master_enables_the_simulated_drive_in_cst() {
    let mut r = rig(FaultsConfig::default());
    let t = run_until(&mut r, 500, enabled).expect("enabled within 0.5 s");
    let s = r.master.status();
    assert_eq!(s.phase, MasterPhase::Running);
    assert_eq!(s.state, Some(Cia402State::OperationEnabled));
    assert_eq!(s.rated_torque_nm, Some(0.05));
    assert_eq!(r.bus.node().power_state(), Cia402State::OperationEnabled);
    assert!(t < 100 * MS, "start-up took {} ms", t / MS);
    // NMT start and the first RPDO (shutdown) go out together, so the first TPDO already shows "ready".
    assert_eq!(
        r.states,
        vec![
            Cia402State::ReadyToSwitchOn,
            Cia402State::SwitchedOn,
            Cia402State::OperationEnabled
        ]
    );
    // The master's torque reaches the plant as current = torque / k_m.
    r.master.set_target_torque_nm(0.03);
    run_until(&mut r, 100, |_| false);
    let k_m = SimParams::default().sea.torque_constant_nm_per_a;
    let i = r.bus.node().plant().state().current_a;
    assert!((i - 0.03 / k_m).abs() < 0.01, "current {i} A");
    let t = r.master.status().torque_actual_nm;
    assert!((t - 0.03).abs() < 1e-4, "torque actual {t} Nm");
}

fn sdo_upload(r: &mut Rig<SimBus>, index: u16, sub: u8) -> Result<u32, SdoError> {
    let now = (r.syncs + 1) * MS;
    let sdo = r.master.sdo_mut().expect("master running");
    sdo.start_upload(ObjAddr::new(index, sub), now).unwrap();
    sdo_wait(r)?;
    let d = r.master.sdo_mut().unwrap().data();
    let mut b = [0u8; 4];
    b[..d.len()].copy_from_slice(d);
    Ok(u32::from_le_bytes(b))
}

fn sdo_download(r: &mut Rig<SimBus>, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoError> {
    let now = (r.syncs + 1) * MS;
    let sdo = r.master.sdo_mut().expect("master running");
    sdo.start_download(ObjAddr::new(index, sub), data, now)
        .unwrap();
    sdo_wait(r).map(|_| ())
}

fn sdo_wait(r: &mut Rig<SimBus>) -> Result<SdoDone, SdoError> {
    for _ in 0..10 {
        let now = (r.syncs + 1) * MS;
        r.cycle(now, Duration::ZERO);
        if let Some(res) = r.master.sdo_mut().unwrap().take_result() {
            return res;
        }
    }
    panic!("no SDO answer in 10 cycles");
}

fn aborted(e: Result<impl std::fmt::Debug, SdoError>) -> SdoAbort {
    match e {
        Err(SdoError::Aborted { abort, .. }) => abort,
        other => panic!("expected an abort, got {other:?}"),
    }
}

#[test]
fn sdo_reads_and_writes_with_correct_abort_codes() {
    let mut r = rig(FaultsConfig::default());
    run_until(&mut r, 500, enabled).unwrap();
    assert_eq!(sdo_upload(&mut r, 0x1000, 0).unwrap(), 0x0002_0192);
    assert_eq!(sdo_upload(&mut r, 0x6061, 0).unwrap(), 10);
    assert_eq!(sdo_upload(&mut r, 0x6076, 0).unwrap(), 50);
    sdo_download(&mut r, 0x6072, 0, &800u16.to_le_bytes()).unwrap();
    assert_eq!(sdo_upload(&mut r, 0x6072, 0).unwrap(), 800);
    assert_eq!(
        aborted(sdo_upload(&mut r, 0x2000, 0)),
        SdoAbort::NoSuchObject
    );
    assert_eq!(
        aborted(sdo_upload(&mut r, 0x1018, 7)),
        SdoAbort::NoSuchSubIndex
    );
    assert_eq!(
        aborted(sdo_download(&mut r, 0x6041, 0, &[0, 0])),
        SdoAbort::ReadOnly
    );
    assert_eq!(
        aborted(sdo_download(&mut r, 0x6060, 0, &[4])),
        SdoAbort::InvalidValue
    );
    assert_eq!(
        aborted(sdo_download(&mut r, 0x1017, 0, &[1, 2, 3, 4])),
        SdoAbort::LengthMismatch
    );
    assert_eq!(
        aborted(sdo_download(&mut r, 0x1600, 0, &[0])),
        SdoAbort::WrongDeviceState
    );
    // A segmented download (more than 4 bytes) to a 2-byte object.
    assert_eq!(
        aborted(sdo_download(&mut r, 0x6040, 0, &[0; 6])),
        SdoAbort::LengthMismatch
    );
    // The device name is longer than 4 bytes: a segmented upload through the shared codec.
    let now = (r.syncs + 1) * MS;
    let sdo = r.master.sdo_mut().unwrap();
    sdo.start_upload(ObjAddr::new(0x1008, 0), now).unwrap();
    assert!(matches!(
        sdo_wait(&mut r),
        Ok(SdoDone::Uploaded { len: 26, .. })
    ));
    assert_eq!(
        r.master.sdo_mut().unwrap().data(),
        b"sead sea-sim CiA 402 drive"
    );
    assert_eq!(
        aborted(sdo_download(&mut r, 0x1008, 0, b"renamed")),
        SdoAbort::ReadOnly
    );
    assert_eq!(
        aborted(sdo_upload(&mut r, 0x100A, 1)),
        SdoAbort::NoSuchSubIndex
    );
    // None of it disturbed the drive.
    assert!(enabled(&r));
}

#[test]
fn heartbeat_loss_is_detected_within_its_timeout() {
    let mut r = rig(FaultsConfig {
        heartbeat_loss: Some(WindowConfig {
            from_s: 1.0,
            to_s: None,
        }),
        ..FaultsConfig::default()
    });
    let lost = |r: &Rig<SimBus>| r.master.status().fault == Some(DriveFault::HeartbeatLost);
    let t = run_until(&mut r, 2000, lost).expect("heartbeat loss detected");
    let cfg = DriveConfig::default();
    let timeout = cfg.heartbeat_timeout_ns;
    let producer = u64::from(cfg.heartbeat_producer_ms) * MS;
    // The last heartbeat came at most one producer period before 1 s; detection follows by the timeout.
    assert!(
        t > 1000 * MS - producer + timeout,
        "detected at {} ms",
        t / MS
    );
    assert!(t <= 1000 * MS + timeout + MS, "detected at {} ms", t / MS);
    assert!(!r.master.status().torque_enabled);
}

#[test]
fn sensor_stream_at_1khz_decodes_without_loss() {
    let mut r = rig(FaultsConfig::default());
    run_until(&mut r, 2000, |_| false);
    let s = r.sensors.stats();
    assert_eq!(s.accepted, 2000);
    assert_eq!((s.lost, s.repeated, s.malformed), (0, 0, 0));
    assert_eq!(r.sensor_rejects, 0);
}

#[test]
fn error_frames_are_reported_and_bus_off_latches() {
    let mut r = rig(FaultsConfig {
        error_frames: Some(ErrorFramesConfig {
            at_s: 0.2,
            count: 3,
            kind: ErrorKindConfig::ErrorPassive,
        }),
        ..FaultsConfig::default()
    });
    run_until(&mut r, 300, |_| false);
    assert_eq!(r.bus_errors, vec![CanErrorKind::ErrorPassive; 3]);
    assert_eq!(r.master.status().bus_warnings, 3);
    assert!(enabled(&r), "error-passive is a warning, not a fault");
    let mut r = rig(FaultsConfig {
        error_frames: Some(ErrorFramesConfig {
            at_s: 0.2,
            count: 1,
            kind: ErrorKindConfig::BusOff,
        }),
        ..FaultsConfig::default()
    });
    run_until(&mut r, 300, |_| false);
    assert_eq!(
        r.master.status().fault,
        Some(DriveFault::Bus(CanErrorKind::BusOff))
    );
}

#[test]
fn drive_fault_latches_and_a_reset_brings_it_back() {
    let mut r = rig(FaultsConfig {
        drive_fault: Some(DriveFaultConfig {
            at_s: 0.3,
            code: 0x2310,
            duration_s: None,
        }),
        ..FaultsConfig::default()
    });
    run_until(&mut r, 300, enabled).unwrap();
    r.master.set_target_torque_nm(0.02);
    let faulted = |r: &Rig<SimBus>| r.master.status().fault.is_some();
    let t = run_until(&mut r, 400, faulted).unwrap();
    assert!(matches!(
        r.master.status().fault,
        Some(DriveFault::Emcy(e)) if e.code == 0x2310
    ));
    assert!(t >= 300 * MS);
    run_until(&mut r, 5, |_| false);
    assert_eq!(r.bus.node().power_state(), Cia402State::Fault);
    assert_eq!(r.bus.node().current_command_a(), 0.0);
    r.master.request_fault_reset();
    run_until(&mut r, 100, |r| {
        r.master.status().state == Some(Cia402State::SwitchOnDisabled)
    })
    .expect("fault reset");
    assert_eq!(r.master.status().fault, None);
    r.master.request_enable();
    run_until(&mut r, 100, enabled).expect("re-enabled after the reset");
}

#[test]
fn a_drive_reporting_another_rated_torque_than_configured_fails_start_up() {
    let bus = SimBus::new(&SimParams::default()).unwrap();
    let cfg = DriveConfig {
        enable_on_start: true,
        expected_rated_torque_nm: Some(0.1),
        ..DriveConfig::default()
    };
    let mut r = Rig::new(bus, cfg);
    run_until(&mut r, 500, |r| {
        r.master.status().phase == MasterPhase::Failed
    })
    .expect("start-up fails");
    let s = r.master.status();
    assert_eq!(
        s.fault,
        Some(DriveFault::RatedTorqueMismatch {
            got_mnm: 50,
            expected_mnm: 100
        })
    );
    assert!(!s.torque_enabled);

    // The configured value matches what the simulated drive reports: it starts.
    let bus = SimBus::new(&SimParams::default()).unwrap();
    let cfg = DriveConfig {
        enable_on_start: true,
        expected_rated_torque_nm: Some(0.05),
        ..DriveConfig::default()
    };
    let mut r = Rig::new(bus, cfg);
    run_until(&mut r, 500, enabled).expect("enabled within 0.5 s");
}
