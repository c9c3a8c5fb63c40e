//! ethercrab's MainDevice against the emulated ESC in-process: scan and identity, SII, PRE-OP → SAFE-OP
//! → OP, CoE SDO read/write/abort, process data with working counter 3, DC, SM watchdog, a SubDevice
//! leaving OP, lost frames, frozen inputs. No network, no root.

use sead_test_support::esc as esc_support;

use esc_support::{Clock, IDENTITY, NAME, ORDER, Wire, esc, run};
use ethercrab::error::{Error, MailboxError};
use ethercrab::subdevice_group::DcConfiguration;
use ethercrab::{DcSync, MainDevice, MainDeviceConfig, PduStorage, SubDeviceState, Timeouts};
use sead::io::cia402::{Cia402State, Command};
use sead::sim::ethercat::{AlState, AlStatusCode};
use std::time::Duration;

const MAX_SUBDEVICES: usize = 4;
const PDI_LEN: usize = 64;
const FRAMES: usize = 16;
const FRAME_DATA: usize = PduStorage::element_size(1100);

fn timeouts() -> Timeouts {
    Timeouts {
        state_transition: Duration::from_millis(1000),
        mailbox_response: Duration::from_millis(200),
        ..esc_support::timeouts(Duration::from_millis(200))
    }
}

fn config() -> MainDeviceConfig {
    MainDeviceConfig {
        dc_static_sync_iterations: 20,
        ..MainDeviceConfig::default()
    }
}

/// One PDU storage per test (they run on parallel threads).
macro_rules! setup {
    ($md:ident, $wire:ident, $clock:ident) => {
        static STORAGE: PduStorage<FRAMES, FRAME_DATA> = PduStorage::new();
        let (tx, rx, pdu_loop) = STORAGE.try_split().expect("split once");
        let $md = MainDevice::new(pdu_loop, timeouts(), config());
        let $wire = Wire::new(esc(), tx, rx);
        let $clock = Clock::new();
    };
}

fn enable_outputs(out: &mut [u8], controlword: u16, torque: i16) {
    out[0..2].copy_from_slice(&controlword.to_le_bytes());
    out[2..4].copy_from_slice(&torque.to_le_bytes());
}

#[test]
fn scan_finds_the_subdevice_with_identity_and_name() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    assert_eq!(group.len(), 1);
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    assert_eq!(
        sd.name(),
        ORDER,
        "ethercrab names a SubDevice by its order number string"
    );
    let description = run(&wire, &clock, sd.description()).expect("description");
    assert_eq!(description.as_deref(), Some(NAME));
    let id = sd.identity();
    assert_eq!(
        (id.vendor_id, id.product_id, id.revision, id.serial),
        (
            IDENTITY.vendor_id,
            IDENTITY.product_code,
            IDENTITY.revision,
            IDENTITY.serial
        )
    );
    assert_eq!(sd.configured_address(), 0x1000);
    assert!(sd.dc_support().any());
    let w = wire.borrow();
    assert_eq!(w.esc.al_state(), AlState::PreOp);
    assert_eq!(w.esc.station_address(), 0x1000);
    assert!(!w.esc.al_error());
    assert_eq!(w.lost, 0);
}

#[test]
fn sii_reads_back_the_image() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    let size = run(&wire, &clock, sd.eeprom_size(&md)).expect("eeprom size");
    assert_eq!(size, 2048);
    let mut buf = [0u8; 64];
    let n = run(&wire, &clock, sd.eeprom_read_raw(&md, 0x0000, &mut buf)).expect("raw read");
    assert_eq!(n, 64);
    let image = wire.borrow().esc.sii_image()[..64].to_vec();
    assert_eq!(&buf[..], &image[..]);
    let mut cats = [0u8; 16];
    run(&wire, &clock, sd.eeprom_read_raw(&md, 0x0040, &mut cats)).expect("categories");
    assert_eq!(
        u16::from_le_bytes([cats[0], cats[1]]),
        10,
        "first category is Strings"
    );
}

#[test]
fn sdo_read_write_and_abort() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<u32>(0x1000, 0)),
        Ok(0x0002_0192)
    );
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<u32>(0x1018, 2)),
        Ok(IDENTITY.product_code)
    );
    assert_eq!(run(&wire, &clock, sd.sdo_read::<u8>(0x1C13, 0)), Ok(2));
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<u16>(0x1C12, 1)),
        Ok(0x1600)
    );
    assert_eq!(
        run(&wire, &clock, sd.sdo_read::<u32>(0x1A00, 3)),
        Ok(0x6064_0020)
    );
    // Normal (not expedited) upload: the 15-byte device name.
    let name = run(&wire, &clock, sd.sdo_read::<[u8; 15]>(0x1008, 0)).expect("device name");
    assert_eq!(&name, NAME.as_bytes());
    // Expedited download, read back.
    run(&wire, &clock, sd.sdo_write(0x6076, 0, 2500u32)).expect("write rated torque");
    assert_eq!(run(&wire, &clock, sd.sdo_read::<u32>(0x6076, 0)), Ok(2500));
    run(&wire, &clock, sd.sdo_write_array(0x1C12, [0x1600u16]))
        .expect("PDO assignment rewritten as itself");
    // Unknown object → abort 0x06020000.
    match run(&wire, &clock, sd.sdo_read::<u32>(0x2FFF, 0)) {
        Err(Error::Mailbox(MailboxError::Aborted {
            code,
            address,
            sub_index,
        })) => {
            assert_eq!(u32::from(code), 0x0602_0000);
            assert_eq!((address, sub_index), (0x2FFF, 0));
        }
        other => panic!("expected an abort, got {other:?}"),
    }
    // Writing a read-only object → 0x06010002; a wrong mode → 0x06090030.
    match run(&wire, &clock, sd.sdo_write(0x6041, 0, 1u16)) {
        Err(Error::Mailbox(MailboxError::Aborted { code, .. })) => {
            assert_eq!(u32::from(code), 0x0601_0002)
        }
        other => panic!("expected an abort, got {other:?}"),
    }
    match run(&wire, &clock, sd.sdo_write(0x6060, 0, 3i8)) {
        Err(Error::Mailbox(MailboxError::Aborted { code, .. })) => {
            assert_eq!(u32::from(code), 0x0609_0030)
        }
        other => panic!("expected an abort, got {other:?}"),
    }
    let stats = wire.borrow().esc.mailbox_stats();
    assert_eq!(stats.aborts, 3);
}

#[test]
fn to_op_with_process_data_and_working_counter_3() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    let group = run(&wire, &clock, group.into_safe_op(&md)).expect("SAFE-OP");
    assert_eq!(wire.borrow().esc.al_state(), AlState::SafeOp);
    {
        let sd = group.subdevice(&md, 0).expect("subdevice 0");
        let io = sd.io_raw();
        assert_eq!((io.outputs().len(), io.inputs().len()), (4, 17));
    }
    let group = run(&wire, &clock, group.into_op(&md)).expect("OP");
    assert_eq!(wire.borrow().esc.al_state(), AlState::Op);

    let steps = [
        Command::Shutdown,
        Command::SwitchOn,
        Command::EnableOperation,
    ];
    let mut last_counter = None;
    for cycle in 0..60u32 {
        {
            let sd = group.subdevice(&md, 0).expect("subdevice 0");
            let mut io = sd.io_raw_mut();
            let cmd = steps[(cycle as usize / 5).min(2)];
            enable_outputs(io.outputs(), cmd.controlword(), 300);
        }
        let resp = run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
        assert_eq!(
            resp.working_counter, 3,
            "one LRW, outputs written and inputs read"
        );
        assert!(resp.all_op());
        let sd = group.subdevice(&md, 0).expect("subdevice 0");
        let io = sd.io_raw();
        let counter = io.inputs()[16];
        if let Some(last) = last_counter {
            assert_ne!(counter, last, "the sample counter moves");
        }
        last_counter = Some(counter);
    }
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    let io = sd.io_raw();
    let i = io.inputs();
    let statusword = u16::from_le_bytes([i[0], i[1]]);
    assert_eq!(
        Cia402State::from_statusword(statusword),
        Some(Cia402State::OperationEnabled)
    );
    assert_eq!(
        i16::from_le_bytes([i[2], i[3]]),
        300,
        "torque actual follows the target"
    );
    let w = wire.borrow();
    assert_eq!(w.esc.app().s.target_torque, 300);
    assert_eq!(w.lost, 0);
}

#[test]
fn dc_sync0_configured() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let mut group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    for mut sd in group.iter_mut(&md) {
        sd.set_dc_sync(DcSync::Sync0);
    }
    let group = run(&wire, &clock, group.into_pre_op_pdi(&md)).expect("PRE-OP + PDI");
    for _ in 0..10 {
        run(&wire, &clock, group.tx_rx_sync_system_time(&md)).expect("system time sync");
    }
    let dc = DcConfiguration {
        start_delay: Duration::from_millis(5),
        sync0_period: Duration::from_millis(1),
        sync0_shift: Duration::ZERO,
    };
    let group = run(&wire, &clock, group.configure_dc_sync(&md, dc)).expect("configure DC");
    let group = run(&wire, &clock, group.into_safe_op(&md)).expect("SAFE-OP");
    let group = run(&wire, &clock, group.request_into_op(&md)).expect("request OP");
    let mut op = false;
    for _ in 0..200 {
        let resp = run(&wire, &clock, group.tx_rx_dc(&md)).expect("tx_rx_dc");
        if resp.all_op() {
            op = true;
            assert_eq!(resp.working_counter, 3);
            break;
        }
    }
    assert!(op, "reached OP");
    std::thread::sleep(Duration::from_millis(10));
    let resp = run(&wire, &clock, group.tx_rx_dc(&md)).expect("tx_rx_dc");
    assert!(resp.extra.dc_system_time > 0);
    let w = wire.borrow();
    let mut act = [0u8; 1];
    w.esc.peek(0x0981, &mut act);
    assert_eq!(act[0] & 0x03, 0x03, "cyclic operation + SYNC0 active");
    let mut cycle = [0u8; 4];
    w.esc.peek(0x09A0, &mut cycle);
    assert_eq!(u32::from_le_bytes(cycle), 1_000_000);
    assert!(w.esc.app().s.sync0_pulses > 0, "SYNC0 fired");
}

#[test]
fn sm_watchdog_drops_outputs_and_leaves_op() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    let group = run(&wire, &clock, group.into_op(&md)).expect("OP");
    for cycle in 0..15usize {
        {
            let sd = group.subdevice(&md, 0).expect("subdevice 0");
            let mut io = sd.io_raw_mut();
            let steps = [
                Command::Shutdown,
                Command::SwitchOn,
                Command::EnableOperation,
            ];
            enable_outputs(io.outputs(), steps[(cycle / 5).min(2)].controlword(), 500);
        }
        run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
    }
    assert_eq!(wire.borrow().esc.app().s.target_torque, 500);
    // The MainDevice stops writing outputs for longer than the 100 ms watchdog.
    clock.skip(150_000_000);
    wire.borrow_mut().esc.poll(clock.now());
    {
        let w = wire.borrow();
        let s = w.esc.app().s;
        assert_eq!(
            (s.watchdog_trips, s.target_torque),
            (1, 0),
            "outputs dropped to safe values"
        );
        assert_eq!(s.state, Cia402State::Fault);
        assert_eq!(w.esc.al_state(), AlState::SafeOp);
        assert_eq!(w.esc.al_status_code(), AlStatusCode::SM_WATCHDOG);
    }
    let (mut wd, mut count) = ([0u8; 2], [0u8; 1]);
    wire.borrow().esc.peek(0x0440, &mut wd);
    wire.borrow().esc.peek(0x0442, &mut count);
    assert_eq!(
        (wd[0] & 1, count[0]),
        (0, 1),
        "0x0440 shows the watchdog expired, 0x0442 counted it"
    );
    let resp = run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
    assert_eq!(resp.subdevice_states[0], SubDeviceState::SafeOp);
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    match run(&wire, &clock, sd.status()) {
        Err(Error::SubDevice(code)) => assert_eq!(u16::from(code), 0x001B),
        other => panic!("expected the SM watchdog code, got {other:?}"),
    }
    // Outputs written again retrigger the watchdog, but the drive stays in SAFE-OP with the error.
    wire.borrow().esc.peek(0x0440, &mut wd);
    assert_eq!(wd[0] & 1, 1);
    assert_eq!(
        wire.borrow().esc.app().s.target_torque,
        0,
        "outputs are not applied outside OP"
    );
}

#[test]
fn subdevice_leaving_op_is_seen_and_recovers() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    let group = run(&wire, &clock, group.into_op(&md)).expect("OP");
    assert!(
        run(&wire, &clock, group.tx_rx(&md))
            .expect("tx_rx")
            .all_op()
    );
    wire.borrow_mut()
        .esc
        .drop_out_of_op(AlStatusCode::SYNC_ERROR);
    let resp = run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
    assert!(!resp.all_op());
    assert_eq!(resp.subdevice_states[0], SubDeviceState::SafeOp);
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    match run(&wire, &clock, sd.status()) {
        Err(Error::SubDevice(code)) => assert_eq!(u16::from(code), 0x001A),
        other => panic!("expected the sync error code, got {other:?}"),
    }
    // OP without acknowledging the error is refused; SAFE-OP + acknowledge, then OP, recovers.
    run(&wire, &clock, sd.register_write(0x0120u16, 0x0008u16)).expect("request OP");
    assert_eq!(wire.borrow().esc.al_state(), AlState::SafeOp);
    run(&wire, &clock, sd.register_write(0x0120u16, 0x0014u16)).expect("acknowledge");
    assert!(!wire.borrow().esc.al_error());
    run(&wire, &clock, sd.register_write(0x0120u16, 0x0008u16)).expect("request OP");
    let resp = run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
    assert!(resp.all_op(), "back in OP");
}

#[test]
fn lost_frame_times_out_then_the_next_cycle_works() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    let group = run(&wire, &clock, group.into_op(&md)).expect("OP");
    wire.borrow_mut().esc.faults_mut().lose_frames = 1;
    match run(&wire, &clock, group.tx_rx(&md)) {
        Err(Error::Timeout(_)) => {}
        other => panic!("expected a timeout, got {other:?}"),
    }
    let resp = run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx after the loss");
    assert_eq!(resp.working_counter, 3);
    assert_eq!(wire.borrow().lost, 1);
}

#[test]
fn frozen_inputs_repeat() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    let group = run(&wire, &clock, group.into_op(&md)).expect("OP");
    run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
    wire.borrow_mut().esc.faults_mut().freeze_inputs = true;
    run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
    let first = group
        .subdevice(&md, 0)
        .expect("sd")
        .io_raw()
        .inputs()
        .to_vec();
    for _ in 0..5 {
        let resp = run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
        assert_eq!(resp.working_counter, 3);
        assert_eq!(
            group.subdevice(&md, 0).expect("sd").io_raw().inputs(),
            &first[..]
        );
    }
    wire.borrow_mut().esc.faults_mut().freeze_inputs = false;
    run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
    assert_ne!(
        group.subdevice(&md, 0).expect("sd").io_raw().inputs(),
        &first[..]
    );
}

#[test]
fn invalid_state_request_sets_code_0x0011() {
    setup!(md, wire, clock);
    let now = || clock.now();
    let group = run(
        &wire,
        &clock,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
    )
    .expect("init");
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    run(&wire, &clock, sd.register_write(0x0120u16, 0x0008u16)).expect("request OP from PRE-OP");
    match run(&wire, &clock, sd.status()) {
        Err(Error::SubDevice(code)) => assert_eq!(u16::from(code), 0x0011),
        other => panic!("expected an invalid state change, got {other:?}"),
    }
    assert_eq!(wire.borrow().esc.al_state(), AlState::PreOp);
}

#[test]
fn enable_on_start_refuses_a_drive_that_is_not_the_simulator() {
    // The demo SubDevice reports vendor 0x0A5E: with `enable_on_start` sead's bring-up reads 0x1018 over
    // CoE and refuses it before configuring anything, naming both identities and the fix.
    use sead::io::ethercat::start::{StartError, bring_up};
    use sead::service::config::{BusSettings, Settings};
    setup!(md, wire, clock);
    let s = Settings::parse(include_str!("../config/ethercat.toml")).expect("ethercat.toml");
    assert!(
        s.cycle.enable_on_start,
        "the shipped EtherCAT config enables on start"
    );
    let BusSettings::Ethercat(e) = &s.bus else {
        panic!("config/ethercat.toml is an EtherCAT config")
    };
    let setup = sead::service::ethercat::ethercat_setup(e, &s);
    let now = || clock.now();
    match run(&wire, &clock, bring_up(&md, &setup, now)) {
        Err(err @ StartError::Axis { .. }) => {
            let StartError::Axis { error, .. } = &err else {
                unreachable!()
            };
            let StartError::NotSimulator { vendor, .. } = **error else {
                panic!("expected the identity refusal, got {err:?}")
            };
            assert_eq!(vendor, 0x0A5E);
            let text = err.to_string();
            assert!(text.starts_with("axis sea: "), "{text}");
            assert!(
                text.contains("enable_on_start = false") && text.contains("0x00000a5e"),
                "{text}"
            );
        }
        other => panic!("expected the identity refusal, got {:?}", other.map(|_| ())),
    }
}

/// The ESC's timing model: by default (a real ESC) a frame's inputs were sampled before it came and show
/// the previous frame's outputs; with `inputs_after_outputs` (the embedded simulator's lockstep) the
/// same frame's. Working counter 3 either way.
#[test]
fn inputs_show_the_previous_frames_outputs_unless_sampled_after_them() {
    for after in [false, true] {
        static STORAGE_A: PduStorage<FRAMES, FRAME_DATA> = PduStorage::new();
        static STORAGE_B: PduStorage<FRAMES, FRAME_DATA> = PduStorage::new();
        let storage = if after { &STORAGE_B } else { &STORAGE_A };
        let (tx, rx, pdu_loop) = storage.try_split().expect("split once");
        let md = MainDevice::new(pdu_loop, timeouts(), config());
        let mut e = esc();
        e.set_inputs_after_outputs(after);
        let wire = Wire::new(e, tx, rx);
        let clock = Clock::new();
        let now = || clock.now();
        let group = run(
            &wire,
            &clock,
            md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(now),
        )
        .expect("init");
        let group = run(&wire, &clock, group.into_op(&md)).expect("OP");
        let steps = [
            Command::Shutdown,
            Command::SwitchOn,
            Command::EnableOperation,
        ];
        let torque_in = |cmd: Command, torque: i16| {
            {
                let sd = group.subdevice(&md, 0).expect("subdevice 0");
                enable_outputs(sd.io_raw_mut().outputs(), cmd.controlword(), torque);
            }
            let resp = run(&wire, &clock, group.tx_rx(&md)).expect("tx_rx");
            assert_eq!(resp.working_counter, 3);
            let sd = group.subdevice(&md, 0).expect("subdevice 0");
            let i = sd.io_raw();
            i16::from_le_bytes([i.inputs()[2], i.inputs()[3]])
        };
        for cycle in 0..20usize {
            torque_in(steps[(cycle / 5).min(2)], 100);
        }
        assert_eq!(torque_in(Command::EnableOperation, 100), 100, "enabled");
        let got = torque_in(Command::EnableOperation, 400);
        assert_eq!(
            got,
            if after { 400 } else { 100 },
            "inputs_after_outputs = {after}"
        );
        assert_eq!(torque_in(Command::EnableOperation, 400), 400);
    }
}
