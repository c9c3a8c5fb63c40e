//! Several emulated ESCs chained on one wire (`sim::ethercat::Line`), in-process: a frame passes through
//! every ESC in order (broadcast working counters add up, auto-increment addresses count positions, a
//! frame lost at one ESC gets no reply), the DL status shows a line; sead's own `bring_up` from
//! `config/exo-ethercat.toml` takes six simulated drives (`SimDrive`) to OP with ethercrab, one LRW for
//! the whole image (working counter 3 per drive), each drive configured and synchronised; with fewer
//! SubDevices than axes the start-up fails naming the first axis without one.

use sead_test_support::esc as esc_support;

use esc_support::{Clock, ETHERCRAB_MAC, Wire, esc, frame, parse, phys, run};
use ethercrab::{MainDevice, PduStorage, Timeouts};
use sead::service::config::{BusSettings, Settings};
use sead::sim::SimParams;
use sead::sim::ethercat::sim_drive::{SimDrive, sim_esc};
use sead::sim::ethercat::{AlState, FrameError, Line};
use std::time::Duration;

const FRAME_DATA: usize = PduStorage::element_size(1100);
const BRD: u8 = 7;
const APRD: u8 = 1;
const APWR: u8 = 2;
const FPRD: u8 = 4;

#[test]
fn a_frame_passes_every_esc_in_order() {
    let mut line = Line::new(vec![esc(), esc(), esc()]).expect("three ESCs");
    assert!(Line::<sead::sim::ethercat::demo::DemoDrive>::new(vec![]).is_none());
    // Position k is ADP = -k for auto-increment commands: give position 1 station address 0x1001, read
    // it back by auto-increment and by configured address; a broadcast read counts every ESC.
    let mut f = frame(
        ETHERCRAB_MAC,
        &[
            (BRD, phys(0, 0x0000), &[0u8; 1]),
            (
                APWR,
                phys(0u16.wrapping_sub(1), 0x0010),
                &0x1001u16.to_le_bytes(),
            ),
            (APRD, phys(0u16.wrapping_sub(1), 0x0010), &[0u8; 2]),
            (FPRD, phys(0x1001, 0x0010), &[0u8; 2]),
            (APRD, phys(0u16.wrapping_sub(2), 0x0110), &[0u8; 2]),
            (APRD, phys(0, 0x0110), &[0u8; 2]),
        ],
    );
    let n = line.process_frame(&mut f, 0).expect("a reply");
    let r = parse(&f[..n]);
    assert_eq!(r[0].wkc, 3, "BRD: one per ESC");
    assert_eq!(r[0].adp(), 3, "BRD: ADP counts the ESCs it passed");
    assert_eq!(r[1].wkc, 1, "APWR reached exactly position 1");
    assert_eq!((r[2].wkc, r[2].u16()), (1, 0x1001));
    assert_eq!((r[3].wkc, r[3].u16()), (1, 0x1001));
    assert_eq!(line.esc(1).expect("position 1").station_address(), 0x1001);
    assert_eq!(line.esc(0).expect("position 0").station_address(), 0);
    // DL status: the last ESC closes port 1's loop, the ones before it show a link there.
    let (last, first) = (r[4].u16(), r[5].u16());
    assert_eq!((last & 0x0020, last & 0x0400), (0, 0x0400), "{last:#06x}");
    assert_eq!(
        (first & 0x0020, first & 0x0400),
        (0x0020, 0),
        "{first:#06x}"
    );
    assert_eq!(
        f[6] & 0x02,
        0x02,
        "source MAC marked by the first SubDevice"
    );
    // A frame lost at the middle ESC gets no reply.
    line.esc_mut(1)
        .expect("position 1")
        .faults_mut()
        .lose_frames = 1;
    let mut f = frame(ETHERCRAB_MAC, &[(BRD, phys(0, 0x0000), &[0u8; 1])]);
    assert_eq!(line.process_frame(&mut f, 0), Err(FrameError::Lost));
    let mut f = frame(ETHERCRAB_MAC, &[(BRD, phys(0, 0x0000), &[0u8; 1])]);
    let n = line.process_frame(&mut f, 0).expect("the next one passes");
    assert_eq!(parse(&f[..n])[0].wkc, 3);
}

fn main_device(
    storage: &'static PduStorage<16, FRAME_DATA>,
) -> (
    MainDevice<'static>,
    ethercrab::PduTx<'static>,
    ethercrab::PduRx<'static>,
) {
    let (tx, rx, pdu_loop) = storage.try_split().expect("split once");
    let md = esc_support::main_device(
        pdu_loop,
        Timeouts {
            mailbox_echo: Duration::from_secs(1),
            mailbox_response: Duration::from_secs(1),
            ..esc_support::timeouts(Duration::from_millis(200))
        },
        20,
    );
    (md, tx, rx)
}

/// `n` simulated drives, seeds 1, 2, ... (as `sea-sim ethercat --axes n`).
fn drives(n: usize) -> Line<SimDrive> {
    let escs = (0..n)
        .map(|k| {
            sim_esc(&SimParams {
                seed: 1 + k as u64,
                ..SimParams::default()
            })
            .expect("simulated ESC")
        })
        .collect();
    Line::new(escs).expect("a line")
}

fn exo() -> Settings {
    Settings::parse(include_str!("../config/exo-ethercat.toml")).expect("exo-ethercat.toml")
}

#[test]
fn sead_brings_six_drives_on_one_segment_to_op() {
    static STORAGE: PduStorage<16, FRAME_DATA> = PduStorage::new();
    let (md, tx, rx) = main_device(&STORAGE);
    let wire = Wire::new(drives(6), tx, rx);
    let clock = Clock::new();
    let settings = exo();
    let BusSettings::Ethercat(e) = &settings.bus else {
        panic!("not an EtherCAT config")
    };
    let setup = sead::service::ethercat::ethercat_setup(e, &settings);
    assert_eq!(setup.drives.len(), 6);
    let (group, drives) = run(
        &wire,
        &clock,
        sead::io::ethercat::start::bring_up(&md, &setup, || clock.now()),
    )
    .expect("bring_up to OP");
    assert_eq!(
        drives.iter().map(|d| d.index).collect::<Vec<_>>(),
        [0, 1, 2, 3, 4, 5],
        "axis k at position k"
    );
    for (k, esc) in wire.borrow().esc.iter().enumerate() {
        assert_eq!(esc.al_state(), AlState::Op, "position {k}");
        let mut act = [0u8; 1];
        esc.peek(0x0981, &mut act);
        assert_eq!(act[0] & 0x03, 0x03, "position {k}: SYNC0 active");
        let mut wd = [0u8; 2];
        esc.peek(0x0420, &mut wd);
        assert_eq!(
            u128::from(u16::from_le_bytes(wd)),
            e.sm_watchdog.as_micros() / 100
        );
    }
    // One frame for the whole image: 3 per drive (outputs written + inputs read), every drive in OP (the
    // exchanges keep the 100 ms SM watchdogs fed; SYNC0 starts 100 ms after its configuration).
    for _ in 0..200 {
        let resp = run(&wire, &clock, group.tx_rx_dc(&md)).expect("tx_rx_dc");
        assert_eq!(resp.working_counter, 18);
        // Ethernet 14 + EtherCAT 2, FRMW system time 10 + 8 + 2, LRW 10 + 6 · (4 + 17) + 2, one AL
        // status read per SubDevice 6 · (10 + 2 + 2): 258 bytes, one frame.
        assert_eq!(wire.borrow().last_len, 258);
        assert_eq!(
            resp.subdevice_states.as_slice(),
            [ethercrab::SubDeviceState::Op; 6]
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let permille = (settings.axes[5].limits.torque_nm / settings.axes[5].drive.rated_torque_nm
        * 1000.0)
        .ceil() as u16;
    for d in &drives {
        let sd = group.subdevice(&md, d.index).expect("the drive");
        assert_eq!(
            run(&wire, &clock, sd.sdo_read::<u16>(0x6072, 0)),
            Ok(permille)
        );
        assert_eq!(run(&wire, &clock, sd.sdo_read::<i8>(0x6061, 0)), Ok(10));
    }
    for d in &drives {
        let sd = group.subdevice(&md, d.index).expect("the drive");
        assert_eq!(sd.io_raw().inputs().len(), 17);
        assert_eq!(sd.io_raw().outputs().len(), 4);
    }
    let w = wire.borrow();
    for esc in w.esc.iter() {
        assert!(esc.app().dc_synchronous(), "SYNC0 drives every node");
        assert!(esc.stats().sync0_pulses > 0);
    }
}

#[test]
fn more_axes_than_subdevices_fails_naming_the_first_missing_axis() {
    static STORAGE: PduStorage<16, FRAME_DATA> = PduStorage::new();
    let (md, tx, rx) = main_device(&STORAGE);
    let wire = Wire::new(drives(4), tx, rx);
    let clock = Clock::new();
    let settings = exo();
    let BusSettings::Ethercat(e) = &settings.bus else {
        panic!("not an EtherCAT config")
    };
    let setup = sead::service::ethercat::ethercat_setup(e, &settings);
    let err = run(
        &wire,
        &clock,
        sead::io::ethercat::start::bring_up(&md, &setup, || clock.now()),
    )
    .err()
    .expect("four SubDevices for six axes");
    assert_eq!(
        err.to_string(),
        "axis ankle_l: no SubDevice at position 4 (the segment has 4)"
    );
    // Two axes on one SubDevice.
    let mut setup = setup;
    setup.drives.truncate(2);
    setup.drives[1].subdevice = setup.drives[0].subdevice;
    static STORAGE2: PduStorage<16, FRAME_DATA> = PduStorage::new();
    let (md, tx, rx) = main_device(&STORAGE2);
    let wire = Wire::new(drives(2), tx, rx);
    let err = run(
        &wire,
        &clock,
        sead::io::ethercat::start::bring_up(&md, &setup, || clock.now()),
    )
    .err()
    .expect("two axes, one SubDevice");
    assert_eq!(
        err.to_string(),
        "axis hip_r: SubDevice 0 is axis hip_l's drive already"
    );
}
