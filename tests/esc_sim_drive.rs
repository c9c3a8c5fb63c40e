//! ethercrab in-process against the simulated drive + sensor board + plant (`SimDrive` over `SimNode`)
//! behind the ESC: objects and aborts from the CAN face's dictionary, CST, the 402 enable sequence over
//! process data, torque reaching the plant, sensor inputs, SM watchdog → zero torque and drive disabled.

use sead_test_support::esc as esc_support;

use esc_support::{Clock, Wire, main_device, run, timeouts};
use ethercrab::error::{Error, MailboxError};
use ethercrab::{PduRx, PduStorage, PduTx};
use sead::io::cia402::{Cia402State, Command, MODE_CST};
use sead::sim::SimParams;
use sead::sim::ethercat::AlState;
use sead::sim::ethercat::sim_drive::sim_esc;
use std::time::Duration;

const FRAME_DATA: usize = PduStorage::element_size(1100);

/// The in-process wire to the simulated drive (`SimDrive` behind the ESC, default parameters).
fn sim_wire(
    tx: PduTx<'static>,
    rx: PduRx<'static>,
) -> std::cell::RefCell<Wire<sead::sim::ethercat::Esc<sead::sim::ethercat::sim_drive::SimDrive>>> {
    Wire::new(
        sim_esc(&SimParams::default()).expect("simulated ESC"),
        tx,
        rx,
    )
}

/// ethercrab's MainDevice, the in-process wire to the simulated drive and the clock; one PDU storage per
/// test (they run on parallel threads).
macro_rules! setup {
    ($md:ident, $wire:ident, $clock:ident) => {
        static STORAGE: PduStorage<16, FRAME_DATA> = PduStorage::new();
        let (tx, rx, pdu_loop) = STORAGE.try_split().expect("split once");
        let $md = main_device(pdu_loop, timeouts(Duration::from_millis(200)), 20);
        let $wire = sim_wire(tx, rx);
        let $clock = Clock::new();
    };
}

#[test]
fn simulated_drive_over_ethercat() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(&wire, &clock, md.init_single_group::<4, 64>(now)).expect("init");
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    assert_eq!(
        sd.identity().product_id,
        0x5EA0_0001,
        "SII identity = the node's 0x1018"
    );
    // The CAN face's objects, through the mailbox.
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<u32>(0x1000, 0)),
        Ok(0x0002_0192)
    );
    let name = run(&wire, &clock, sd.sdo_read::<[u8; 26]>(0x1008, 0))
        .expect("device name (segmented on CAN)");
    assert_eq!(&name, b"sead sea-sim CiA 402 drive");
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<u32>(0x1A00, 3)),
        Ok(0x6064_0020)
    );
    run(&wire, &clock, sd.sdo_write(0x6060, 0, MODE_CST)).expect("CST");
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<i8>(0x6061, 0)),
        Ok(MODE_CST)
    );
    let rated = run(&wire, &clock, sd.sdo_read::<u32>(0x6076, 0)).expect("rated torque");
    assert!(rated > 0);
    match run(&wire, &clock, sd.sdo_read::<u32>(0x2FFF, 0)) {
        Err(Error::Mailbox(MailboxError::Aborted { code, .. })) => {
            assert_eq!(u32::from(code), 0x0602_0000)
        }
        other => panic!("expected an abort, got {other:?}"),
    }
    match run(&wire, &clock, sd.sdo_write(0x1000, 0, 1u32)) {
        Err(Error::Mailbox(MailboxError::Aborted { code, .. })) => {
            assert_eq!(u32::from(code), 0x0601_0002)
        }
        other => panic!("expected a read-only abort, got {other:?}"),
    }
    let group = run(&wire, &clock, group.into_op(&md)).expect("OP");
    let steps = [
        Command::Shutdown,
        Command::SwitchOn,
        Command::EnableOperation,
    ];
    let mut counters = Vec::new();
    for k in 0..300usize {
        {
            let sd = group.subdevice(&md, 0).expect("subdevice 0");
            let mut io = sd.io_raw_mut();
            let o = io.outputs();
            o[0..2].copy_from_slice(&steps[(k / 5).min(2)].controlword().to_le_bytes());
            o[2..4].copy_from_slice(&200i16.to_le_bytes());
        }
        let resp = run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
        assert_eq!(resp.working_counter, 3);
        counters.push(group.subdevice(&md, 0).expect("sd").io_raw().inputs()[16]);
    }
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    let i = sd.io_raw().inputs().to_vec();
    let statusword = u16::from_le_bytes([i[0], i[1]]);
    assert_eq!(
        Cia402State::from_statusword(statusword),
        Some(Cia402State::OperationEnabled),
        "{statusword:#06x}"
    );
    let torque_actual = i16::from_le_bytes([i[2], i[3]]);
    assert!(
        torque_actual > 150,
        "torque actual {torque_actual} ‰ follows the 200 ‰ target"
    );
    counters.dedup();
    assert!(
        counters.len() > 250,
        "the sensor counter moves every cycle ({} distinct)",
        counters.len()
    );
    {
        let w = wire.borrow();
        let app = w.esc.app();
        assert!(app.stats.syncs >= 300 && app.stats.sensor_frames >= 300 && app.stats.tpdos >= 290);
        assert!(
            app.node().current_command_a().abs() > 0.0,
            "the plant gets current"
        );
    }
    // The MainDevice goes silent: the SM watchdog stops the torque and disables the drive.
    clock.skip(150_000_000);
    wire.borrow_mut().esc.poll(clock.now());
    {
        let w = wire.borrow();
        assert_eq!(w.esc.al_state(), AlState::SafeOp);
        assert_eq!(w.esc.app().node().current_command_a(), 0.0, "zero torque");
        assert_eq!(w.esc.app().stats.safe_stops, 2, "watchdog, then leaving OP");
    }
    // SAFE-OP inputs stay live: the drive reports itself disabled and the torque decays to zero.
    for _ in 0..50 {
        run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
        std::thread::sleep(Duration::from_micros(1100));
    }
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    let i = sd.io_raw().inputs().to_vec();
    let state = Cia402State::from_statusword(u16::from_le_bytes([i[0], i[1]]));
    assert_eq!(state, Some(Cia402State::SwitchOnDisabled));
    assert_eq!(i16::from_le_bytes([i[2], i[3]]), 0, "torque actual");
}

/// sead's own start-up (`bring_up`, as `config/ethercat.toml` sets it) against the simulated drive:
/// CST, 0x6076 checked, the drive's clamps 0x6072 / 0x6073 written and read back, the supervision objects,
/// the SM watchdog, OP.
#[test]
fn sead_bring_up_sets_the_drive_limits_and_supervision() {
    use sead::service::config::{BusSettings, Settings};
    setup!(md, wire, clock);
    let settings = Settings::parse(include_str!("../config/ethercat.toml")).expect("config");
    let BusSettings::Ethercat(e) = &settings.bus else {
        panic!("not an EtherCAT config")
    };
    let setup = sead::service::ethercat::ethercat_setup(e, &settings);
    let (group, drives) = run(
        &wire,
        &clock,
        sead::io::ethercat::start::bring_up(&md, &setup, || clock.now()),
    )
    .expect("bring_up to OP");
    assert_eq!(wire.borrow().esc.al_state(), AlState::Op);
    assert_eq!(drives.len(), 1);
    let sd = group.subdevice(&md, drives[0].index).expect("the drive");
    // 0.15 Nm of 0.05 Nm rated: 3000 per mille, in both clamps (as the CAN path writes them).
    let permille = (settings.first().limits.torque_nm / settings.first().drive.rated_torque_nm
        * 1000.0)
        .ceil() as u16;
    assert_eq!(permille, 3000);
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<u16>(0x6072, 0)),
        Ok(permille)
    );
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<u16>(0x6073, 0)),
        Ok(permille)
    );
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<i8>(0x6061, 0)),
        Ok(MODE_CST)
    );
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<i16>(0x6007, 0)),
        Ok(e.abort_connection_option)
    );
    let ticks: u16 = run(&wire, &clock, sd.register_read(0x0420u16)).expect("SM watchdog");
    assert_eq!(u128::from(ticks), e.sm_watchdog.as_micros() / 100);
    // Distributed clocks as configured (ethercat.dc_sync0 = true): SYNC0 at loop.period_us, active, its
    // start a whole number of periods, and pulses once the start time has passed.
    assert!(e.dc_sync0);
    let w = wire.borrow();
    let mut act = [0u8; 1];
    w.esc.peek(0x0981, &mut act);
    assert_eq!(act[0] & 0x03, 0x03, "cyclic operation + SYNC0 active");
    let mut cycle = [0u8; 4];
    w.esc.peek(0x09A0, &mut cycle);
    assert_eq!(
        u128::from(u32::from_le_bytes(cycle)),
        settings.cycle.period.as_nanos()
    );
    let mut start = [0u8; 8];
    w.esc.peek(0x0990, &mut start);
    let start = u64::from_le_bytes(start);
    assert!(start > 0);
    assert_eq!(u128::from(start) % settings.cycle.period.as_nanos(), 0);
    drop(w);
    std::thread::sleep(Duration::from_millis(150));
    let resp = run(&wire, &clock, group.tx_rx_dc(&md)).expect("tx_rx_dc");
    assert_eq!(resp.working_counter, 3);
    let w = wire.borrow();
    assert!(w.esc.app().dc_synchronous(), "SYNC0 drives the node's SYNC");
    assert!(w.esc.stats().sync0_pulses > 0 && w.esc.app().stats().syncs > 0);
}
