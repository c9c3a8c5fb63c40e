//! The simulated drive and sensor board over the in-process bus, driven frame by frame with the shared
//! codecs: what a CiA 301/402 master sees.

use core::time::Duration;

use sead::io::can::{Bus, BusEvent, CanErrorKind, CanFrame};
use sead::io::canopen::NodeId;
use sead::io::canopen::emcy::Emcy;
use sead::io::canopen::nmt::{
    NmtCommand, NmtState, NmtTarget, decode_heartbeat, encode_nmt, encode_sync,
};
use sead::io::canopen::pdo::Rpdo1;
use sead::io::canopen::sdo::{Initiate, ObjAddr, SdoAbort, SdoRequest, SdoResponse};
use sead::io::cia402::{Cia402State, Command};
use sead::io::sensor::{SHIPPED_DBC, SensorLayout};
use sead::plant::HumanMotion;
use sead::sim::faults::{
    DriveFaultConfig, DropConfig, ErrorFramesConfig, FaultsConfig, FreezeConfig, SensorChannel,
    WindowConfig,
};
use sead::sim::{SimBus, SimParams};

use sead_test_support::frames::{
    cycle, drain, enable, frames_with_id, node, read, sdo, state_of, tpdo, write,
};

fn bus_with(faults: FaultsConfig) -> SimBus {
    SimBus::new(&SimParams {
        faults,
        ..SimParams::default()
    })
    .unwrap()
}

#[test]
fn boots_pre_operational_and_enables_in_cst() {
    let mut bus = bus_with(FaultsConfig::default());
    let boot = drain(&mut bus);
    assert_eq!(
        boot,
        vec![BusEvent::Frame(CanFrame::new(0x701, &[0]).unwrap())]
    );
    // Pre-operational: SYNC brings the sensor frame but no TPDO.
    let ev = cycle(&mut bus, None);
    assert!(tpdo(&ev).is_none());
    assert_eq!(frames_with_id(&ev, 0x120).len(), 1);
    assert_eq!(read(&mut bus, 0x1000, 0), Ok(0x0002_0192));
    let states = enable(&mut bus);
    assert_eq!(
        states,
        vec![
            Cia402State::ReadyToSwitchOn,
            Cia402State::SwitchedOn,
            Cia402State::OperationEnabled
        ]
    );
    assert_eq!(read(&mut bus, 0x6061, 0), Ok(10));
    assert_eq!(bus.node().nmt_state(), NmtState::Operational);
}

#[test]
fn target_torque_drives_the_plant_only_when_enabled() {
    let rated = SimParams::default().rated_torque_nm;
    let mut bus = bus_with(FaultsConfig::default());
    // 200 ‰ before enabling: no current.
    write(&mut bus, 0x6060, 0, &[10]).unwrap();
    bus.send(&encode_nmt(NmtCommand::Start, NmtTarget::All))
        .unwrap();
    for _ in 0..50 {
        cycle(
            &mut bus,
            Some(Rpdo1 {
                controlword: 0,
                target_torque: 200,
            }),
        );
    }
    assert_eq!(bus.node().plant().state().current_a, 0.0);
    enable(&mut bus);
    let mut last = Vec::new();
    for _ in 0..200 {
        last = cycle(
            &mut bus,
            Some(Rpdo1 {
                controlword: Command::EnableOperation.controlword(),
                target_torque: 1000,
            }),
        );
    }
    let expected_a = rated / SimParams::default().sea.torque_constant_nm_per_a;
    let i = bus.node().plant().state().current_a;
    assert!(
        (i - expected_a).abs() < 1e-3 * expected_a,
        "current {i} A, want {expected_a} A"
    );
    // Torque actual in the TPDO reports it back, per mille.
    assert_eq!(tpdo(&last).unwrap().torque_actual, 1000);
    // Against the clamped joint the rated torque, less the screw's friction, loads the spring.
    let f = bus.node().plant().state().force_n;
    assert!(f > 20.0, "force {f} N");
}

#[test]
fn sdo_server_answers_with_cia301_abort_codes() {
    let mut bus = bus_with(FaultsConfig::default());
    drain(&mut bus);
    assert_eq!(read(&mut bus, 0x2345, 0), Err(SdoAbort::NoSuchObject));
    assert_eq!(read(&mut bus, 0x1018, 9), Err(SdoAbort::NoSuchSubIndex));
    assert_eq!(write(&mut bus, 0x6041, 0, &[0, 0]), Err(SdoAbort::ReadOnly));
    assert_eq!(write(&mut bus, 0x1000, 0, &[0; 4]), Err(SdoAbort::ReadOnly));
    assert_eq!(
        write(&mut bus, 0x1017, 0, &[1]),
        Err(SdoAbort::LengthMismatch)
    );
    assert_eq!(
        write(&mut bus, 0x6060, 0, &[3]),
        Err(SdoAbort::InvalidValue)
    );
    assert_eq!(
        write(&mut bus, 0x6072, 0, &[0, 0]),
        Err(SdoAbort::ValueTooLow)
    );
    // The PDO mapping is fixed: it may be rewritten the CiA 301 way, but only as itself.
    assert_eq!(
        write(&mut bus, 0x1A00, 1, &0x6041_0010u32.to_le_bytes()),
        Err(SdoAbort::WrongDeviceState)
    );
    write(&mut bus, 0x1A00, 0, &[0]).unwrap();
    assert_eq!(
        write(&mut bus, 0x1A00, 1, &0x6077_0010u32.to_le_bytes()),
        Err(SdoAbort::NotMappable)
    );
    write(&mut bus, 0x1A00, 1, &0x6041_0010u32.to_le_bytes()).unwrap();
    assert_eq!(
        write(&mut bus, 0x1A00, 0, &[2]),
        Err(SdoAbort::InvalidValue)
    );
    write(&mut bus, 0x1A00, 0, &[3]).unwrap();
    assert_eq!(read(&mut bus, 0x1A00, 3), Ok(0x6064_0020));
    // Reads and writes that succeed.
    write(&mut bus, 0x1017, 0, &250u16.to_le_bytes()).unwrap();
    assert_eq!(read(&mut bus, 0x1017, 0), Ok(250));
    assert_eq!(read(&mut bus, 0x6076, 0), Ok(50));
    // Segment requests outside a transfer, and garbage command specifiers.
    let seg = SdoRequest::UploadSegment { toggle: false };
    assert!(matches!(
        sdo(&mut bus, seg),
        SdoResponse::Abort {
            abort: SdoAbort::BadCommandSpecifier,
            ..
        }
    ));
    // Once operational, PDO parameters are locked.
    bus.send(&encode_nmt(NmtCommand::Start, NmtTarget::All))
        .unwrap();
    drain(&mut bus);
    assert_eq!(
        write(&mut bus, 0x1A00, 0, &[0]),
        Err(SdoAbort::WrongDeviceState)
    );
}

#[test]
fn heartbeat_at_its_period_and_stops_when_lost() {
    let mut bus = bus_with(FaultsConfig {
        heartbeat_loss: Some(WindowConfig {
            from_s: 0.5,
            to_s: None,
        }),
        ..FaultsConfig::default()
    });
    drain(&mut bus);
    let mut beats = Vec::new();
    for k in 1..=1000u64 {
        for e in cycle(&mut bus, None) {
            if let BusEvent::Frame(f) = e
                && f.id() == 0x701
            {
                assert_eq!(decode_heartbeat(&f), Ok(NmtState::PreOperational));
                beats.push(k);
            }
        }
    }
    // 100 ms producer time: at 100, 200, .., 400 ms; none from 500 ms on.
    assert_eq!(beats, vec![100, 200, 300, 400]);
}

#[test]
fn sensor_stream_counts_without_gaps_and_drops_when_told() {
    let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
    let mut bus = bus_with(FaultsConfig {
        drop_sensor: Some(DropConfig {
            from_s: 0.1005,
            to_s: Some(0.1105),
            every: 2,
        }),
        ..FaultsConfig::default()
    });
    drain(&mut bus);
    let mut counters = Vec::new();
    for _ in 0..1000 {
        let f = frames_with_id(&cycle(&mut bus, None), 0x120);
        counters.extend(
            f.iter()
                .map(|f| layout.decode_raw(f.data()).unwrap().counter),
        );
    }
    // 10 SYNCs in the window, every second dropped.
    assert_eq!(counters.len(), 995);
    assert_eq!(bus.node().stats().sensor_dropped, 5);
    let gaps = counters
        .windows(2)
        .filter(|w| w[1] != w[0].wrapping_add(1))
        .count();
    assert_eq!(gaps, 5);
}

#[test]
fn frozen_channel_repeats_its_value() {
    let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
    let mut bus = SimBus::new(&SimParams {
        human: HumanMotion::Free,
        faults: FaultsConfig {
            freeze_sensor: Some(FreezeConfig {
                from_s: 0.0,
                to_s: None,
                channel: SensorChannel::Spring,
            }),
            ..FaultsConfig::default()
        },
        ..SimParams::default()
    })
    .unwrap();
    let spring: Vec<u16> = (0..300)
        .flat_map(|_| frames_with_id(&cycle(&mut bus, None), 0x120))
        .map(|f| layout.decode_raw(f.data()).unwrap().spring_adc)
        .collect();
    assert_eq!(spring.len(), 300);
    assert!(spring.iter().all(|&s| s == spring[0]));
}

#[test]
fn drive_fault_sends_emcy_and_needs_a_reset() {
    let mut bus = bus_with(FaultsConfig {
        drive_fault: Some(DriveFaultConfig {
            at_s: 0.010,
            code: 0x2310,
            duration_s: None,
        }),
        ..FaultsConfig::default()
    });
    drain(&mut bus);
    enable(&mut bus);
    let run = Rpdo1 {
        controlword: Command::EnableOperation.controlword(),
        target_torque: 100,
    };
    let mut emcy = Vec::new();
    let mut states = Vec::new();
    for _ in 0..10 {
        let ev = cycle(&mut bus, Some(run));
        emcy.extend(frames_with_id(&ev, 0x081));
        states.push(state_of(&ev));
    }
    assert_eq!(emcy.len(), 1);
    let e = Emcy::decode(&emcy[0]).unwrap();
    assert_eq!((e.code, e.register), (0x2310, 0x03));
    assert_eq!(*states.last().unwrap(), Cia402State::Fault);
    assert_eq!(read(&mut bus, 0x603F, 0), Ok(0x2310));
    assert_eq!(bus.node().current_command_a(), 0.0);
    // Fault reset on the rising edge of bit 7: EMCY "error reset", then switch on disabled.
    let ev = cycle(
        &mut bus,
        Some(Rpdo1 {
            controlword: Command::FaultReset.controlword(),
            target_torque: 0,
        }),
    );
    let reset = frames_with_id(&ev, 0x081);
    assert_eq!(reset.len(), 1);
    assert!(Emcy::decode(&reset[0]).unwrap().is_reset());
    assert_eq!(state_of(&ev), Cia402State::SwitchOnDisabled);
    assert_eq!(read(&mut bus, 0x603F, 0), Ok(0));
}

#[test]
fn error_frames_arrive_as_bus_errors() {
    let mut bus = bus_with(FaultsConfig {
        error_frames: Some(ErrorFramesConfig {
            at_s: 0.003,
            count: 4,
            kind: sead::sim::faults::ErrorKindConfig::ErrorPassive,
        }),
        ..FaultsConfig::default()
    });
    drain(&mut bus);
    let mut errors = Vec::new();
    for k in 1..=10 {
        for e in cycle(&mut bus, None) {
            if let BusEvent::Error(kind) = e {
                errors.push((k, kind));
            }
        }
    }
    assert_eq!(errors, vec![(3, CanErrorKind::ErrorPassive); 4]);
}

#[test]
fn nmt_reset_node_reboots_into_defaults() {
    let mut bus = bus_with(FaultsConfig::default());
    drain(&mut bus);
    enable(&mut bus);
    write(&mut bus, 0x1017, 0, &500u16.to_le_bytes()).unwrap();
    bus.send(&encode_nmt(NmtCommand::ResetNode, NmtTarget::Node(node())))
        .unwrap();
    let ev = drain(&mut bus);
    assert_eq!(frames_with_id(&ev, 0x701)[0].data(), &[0]);
    assert_eq!(bus.node().nmt_state(), NmtState::PreOperational);
    assert_eq!(bus.node().power_state(), Cia402State::SwitchOnDisabled);
    assert_eq!(read(&mut bus, 0x1017, 0), Ok(100));
    assert_eq!(read(&mut bus, 0x6060, 0), Ok(0));
    // A command for another node is not ours.
    bus.send(&encode_nmt(
        NmtCommand::Start,
        NmtTarget::Node(NodeId::new(2).unwrap()),
    ))
    .unwrap();
    assert_eq!(bus.node().nmt_state(), NmtState::PreOperational);
    // Time without SYNC still brings heartbeats.
    bus.advance(Duration::from_millis(100));
    assert_eq!(frames_with_id(&drain(&mut bus), 0x701).len(), 1);
}

#[test]
fn lockstep_runs_repeat_bit_for_bit() {
    let run = |seed| {
        let mut bus = SimBus::new(&SimParams {
            seed,
            ..SimParams::default()
        })
        .unwrap();
        enable(&mut bus);
        let mut all = Vec::new();
        for k in 0..300i16 {
            all.extend(cycle(
                &mut bus,
                Some(Rpdo1 {
                    controlword: Command::EnableOperation.controlword(),
                    target_torque: 3 * k,
                }),
            ));
        }
        all
    };
    let a = run(7);
    assert_eq!(a, run(7));
    assert_ne!(a, run(8), "the seed changes the sensor noise");
}

#[test]
fn free_run_steps_on_its_own_clock_and_sync_only_samples() {
    use sead::sim::{SimNode, Timing};
    let mut n = SimNode::new(&SimParams {
        timing: Timing::FreeRun,
        ..SimParams::default()
    })
    .unwrap();
    n.poll(5_000_000);
    let start = n.stats().plant_steps;
    n.poll(15_000_000);
    assert_eq!(n.stats().plant_steps - start, 10);
    n.handle(&encode_sync(), 15_100_000);
    assert_eq!(n.stats().plant_steps - start, 10);
    assert_eq!(n.stats().sensor_frames, 1);
}

#[test]
fn delayed_sensor_frames_arrive_late_in_order() {
    let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
    let mut bus = bus_with(FaultsConfig {
        delay_sensor: Some(sead::sim::faults::DelayConfig {
            from_s: 0.0,
            to_s: Some(0.0105),
            delay_s: 0.003,
        }),
        ..FaultsConfig::default()
    });
    drain(&mut bus);
    let mut per_sync = Vec::new();
    for _ in 0..20 {
        let c: Vec<u8> = frames_with_id(&cycle(&mut bus, None), 0x120)
            .iter()
            .map(|f| layout.decode_raw(f.data()).unwrap().counter)
            .collect();
        per_sync.push(c);
    }
    // SYNCs 1..=10 are held 3 periods: nothing for the first 3, then each 3 late; from SYNC 11 the new
    // frame follows the last delayed one in the same cycle.
    assert!(per_sync[..3].iter().all(Vec::is_empty));
    assert_eq!(per_sync[3], vec![0]);
    assert_eq!(per_sync[9], vec![6]);
    assert_eq!(per_sync[10], vec![7, 10]);
    assert_eq!(per_sync[12], vec![9, 12]);
    assert_eq!(per_sync[13], vec![13]);
    assert_eq!(bus.node().stats().sensor_delayed, 10);
}

#[test]
fn noise_burst_widens_the_spread_only_in_its_window() {
    let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
    let mut bus = bus_with(FaultsConfig {
        noise_burst: Some(sead::sim::faults::NoiseConfig {
            from_s: 0.2005,
            to_s: Some(0.4005),
            channel: SensorChannel::Spring,
            amplitude: 300,
        }),
        ..FaultsConfig::default()
    });
    let spring: Vec<i32> = (0..600)
        .flat_map(|_| frames_with_id(&cycle(&mut bus, None), 0x120))
        .map(|f| i32::from(layout.decode_raw(f.data()).unwrap().spring_adc))
        .collect();
    let spread = |xs: &[i32]| xs.iter().max().unwrap() - xs.iter().min().unwrap();
    assert!(spread(&spring[..200]) < 10);
    assert!(spread(&spring[200..400]) > 300);
    assert!(spread(&spring[400..]) < 10);
}

#[test]
fn max_torque_clamps_the_command_and_sets_internal_limit() {
    let rated = SimParams::default().rated_torque_nm;
    let k_m = SimParams::default().sea.torque_constant_nm_per_a;
    let mut bus = bus_with(FaultsConfig::default());
    write(&mut bus, 0x6072, 0, &100u16.to_le_bytes()).unwrap();
    enable(&mut bus);
    let run = |t| Rpdo1 {
        controlword: Command::EnableOperation.controlword(),
        target_torque: t,
    };
    let ev = cycle(&mut bus, Some(run(-500)));
    assert!((bus.node().current_command_a() + 0.1 * rated / k_m).abs() < 1e-12);
    assert_ne!(tpdo(&ev).unwrap().statusword & (1 << 11), 0);
    let ev = cycle(&mut bus, Some(run(50)));
    assert!((bus.node().current_command_a() - 0.05 * rated / k_m).abs() < 1e-12);
    assert_eq!(tpdo(&ev).unwrap().statusword & (1 << 11), 0);
}

#[test]
fn short_rpdo_is_refused_with_an_emcy_and_a_disabled_tpdo_stays_quiet() {
    let mut bus = bus_with(FaultsConfig::default());
    write(&mut bus, 0x1800, 1, &(0x8000_0181u32).to_le_bytes()).unwrap();
    bus.send(&encode_nmt(NmtCommand::Start, NmtTarget::All))
        .unwrap();
    drain(&mut bus);
    bus.send(&CanFrame::new(0x201, &[0x06, 0x00]).unwrap())
        .unwrap();
    let ev = drain(&mut bus);
    let e = Emcy::decode(&frames_with_id(&ev, 0x081)[0]).unwrap();
    assert_eq!((e.code, e.register & 0x11), (0x8210, 0x11));
    let ev = cycle(&mut bus, None);
    assert!(tpdo(&ev).is_none());
    assert_eq!(frames_with_id(&ev, 0x120).len(), 1);
    // The controlword of the refused RPDO was not applied.
    assert_eq!(bus.node().power_state(), Cia402State::SwitchOnDisabled);
}

#[test]
fn expedited_download_without_size_takes_the_objects_length() {
    let mut bus = bus_with(FaultsConfig::default());
    drain(&mut bus);
    // 22 = expedited, size not indicated: 900 into the u16 0x6072, padded to 4 bytes.
    let raw = [0x22, 0x72, 0x60, 0x00, 0x84, 0x03, 0, 0];
    let r = sdo(
        &mut bus,
        SdoRequest::from_bytes(&raw).expect("a valid request"),
    );
    assert_eq!(
        r,
        SdoResponse::InitiateDownload {
            addr: ObjAddr::new(0x6072, 0)
        }
    );
    assert_eq!(read(&mut bus, 0x6072, 0), Ok(900));
    // With the size indicated, 4 bytes into a u16 is still a length mismatch.
    assert_eq!(
        write(&mut bus, 0x6072, 0, &[0x84, 0x03, 0, 0]),
        Err(SdoAbort::LengthMismatch)
    );
}

#[test]
fn long_rpdo_is_applied_from_its_mapped_bytes_with_an_emcy() {
    let mut bus = bus_with(FaultsConfig::default());
    bus.send(&encode_nmt(NmtCommand::Start, NmtTarget::All))
        .unwrap();
    drain(&mut bus);
    // Shutdown (0x0006) and 8 bytes where 4 are mapped.
    bus.send(&CanFrame::new(0x201, &[0x06, 0x00, 0, 0, 0xAA, 0xBB, 0xCC, 0xDD]).unwrap())
        .unwrap();
    let ev = drain(&mut bus);
    let e = Emcy::decode(&frames_with_id(&ev, 0x081)[0]).unwrap();
    assert_eq!((e.code, e.register & 0x11), (0x8220, 0x11));
    assert_eq!(bus.node().power_state(), Cia402State::ReadyToSwitchOn);
}

#[test]
fn segmented_upload_checks_the_toggle_bit() {
    let mut bus = bus_with(FaultsConfig::default());
    drain(&mut bus);
    let addr = ObjAddr::new(0x100A, 0);
    let r = sdo(&mut bus, SdoRequest::InitiateUpload { addr });
    let SdoResponse::InitiateUpload {
        init: Initiate::Segmented { size: Some(n) },
        ..
    } = r
    else {
        panic!("segmented initiate expected, got {r:?}");
    };
    let mut text = Vec::new();
    let mut toggle = false;
    loop {
        match sdo(&mut bus, SdoRequest::UploadSegment { toggle }) {
            SdoResponse::UploadSegment {
                toggle: t,
                seg,
                last,
            } => {
                assert_eq!(t, toggle);
                text.extend_from_slice(seg.data());
                if last {
                    break;
                }
            }
            other => panic!("segment expected, got {other:?}"),
        }
        toggle = !toggle;
    }
    assert_eq!(text.len() as u32, n);
    assert!(text.starts_with(b"sead "));
    // A repeated toggle aborts the transfer (0x05030000); then there is no transfer at all.
    sdo(&mut bus, SdoRequest::InitiateUpload { addr });
    sdo(&mut bus, SdoRequest::UploadSegment { toggle: false });
    assert!(matches!(
        sdo(&mut bus, SdoRequest::UploadSegment { toggle: false }),
        SdoResponse::Abort {
            abort: SdoAbort::ToggleNotAlternated,
            ..
        }
    ));
    assert!(matches!(
        sdo(&mut bus, SdoRequest::UploadSegment { toggle: true }),
        SdoResponse::Abort {
            abort: SdoAbort::BadCommandSpecifier,
            ..
        }
    ));
}

#[test]
fn an_unread_bus_drops_the_newest_and_counts_them() {
    let mut bus = bus_with(FaultsConfig::default());
    // Boot-up, one sensor frame per SYNC and the heartbeats, never read: the receive queue holds 256.
    for _ in 0..300 {
        bus.send(&encode_sync()).unwrap();
    }
    let produced = 1 + 300 + bus.node().stats().heartbeats;
    assert_eq!(bus.node().stats().heartbeats, 3);
    assert_eq!(bus.rx_overflow(), produced - 256);
    let first = bus.try_recv().unwrap().unwrap();
    assert_eq!(
        first.event,
        BusEvent::Frame(CanFrame::new(0x701, &[0]).unwrap())
    );
}

/// Motor current after one cycle (RPDO1 with `torque` ‰, then SYNC), from an enabled drive at rest.
fn current_after_cycles(rpdo_transmission: u8) -> [f64; 2] {
    let mut bus = bus_with(FaultsConfig::default());
    write(&mut bus, 0x1400, 2, &[rpdo_transmission]).unwrap();
    enable(&mut bus);
    for _ in 0..3 {
        cycle(
            &mut bus,
            Some(Rpdo1 {
                controlword: Command::EnableOperation.controlword(),
                target_torque: 0,
            }),
        );
    }
    assert_eq!(bus.node().plant().state().current_a, 0.0);
    let torque = Rpdo1 {
        controlword: Command::EnableOperation.controlword(),
        target_torque: 500,
    };
    std::array::from_fn(|_| {
        cycle(&mut bus, Some(torque));
        bus.node().plant().state().current_a
    })
}

#[test]
fn a_synchronous_rpdo_acts_at_the_next_sync_an_event_driven_one_at_once() {
    // Transmission type 1 (what sead's start-up writes): the command of cycle k drives the plant from
    // the SYNC of cycle k+1 on, as a drive latches it. The period after cycle k's SYNC ran on the one before.
    let [k, k1] = current_after_cycles(1);
    assert_eq!(k, 0.0, "acted in the period it arrived");
    assert!(k1 > 0.0, "not acted at the next SYNC");
    // Type 255 (event-driven, the device's default): on receipt, so already over cycle k's period.
    let [k, _] = current_after_cycles(255);
    assert!(k > 0.0, "an event-driven RPDO waited for a SYNC");
}
