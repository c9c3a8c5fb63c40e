//! ethercrab's MainDevice over a real network interface (AF_PACKET, one end of a veth pair) against
//! `sea-sim ethercat` (the simulated drive + plant, or `--demo`) on the other end. Needs root (CAP_NET_RAW); `scripts/ethercat-tests.sh` creates the
//! namespace and the veth pair, starts the simulator and runs this with `SEAD_ETHERCAT_IFACE` set.
//! Tests run one at a time (`--test-threads=1`): each one initialises the segment from scratch.

use ethercrab::error::{Error, MailboxError};
use ethercrab::{MainDevice, PduStorage, SubDeviceState};
use sead::io::cia402::{Cia402State, Command, MODE_CST};
use sead::io::ethercat::clock::{ethercat_now, monotonic_ns};
use sead::io::ethercat::raw::{PduLink, RawSocket};
use sead::sim::ethercat::demo::{IDENTITY, NAME, ORDER};
use std::time::{Duration, Instant};

const MAX_SUBDEVICES: usize = 4;
const PDI_LEN: usize = 64;
const FRAMES: usize = 16;
const FRAME_DATA: usize = PduStorage::element_size(1100);

fn iface() -> String {
    std::env::var("SEAD_ETHERCAT_IFACE")
        .expect("SEAD_ETHERCAT_IFACE names the MainDevice's interface")
}

/// Run one of ethercrab's futures on this thread, its frames over the interface (no deadline: ethercrab's
/// own timeouts end it).
macro_rules! run {
    ($link:expr, $fut:expr) => {
        $link
            .run($fut, None, monotonic_ns)
            .expect("without a deadline it runs to the end")
    };
}

/// A MainDevice and the PDU link (sead's `PduLink` on an AF_PACKET socket) that carries its frames.
fn main_device(storage: &'static PduStorage<FRAMES, FRAME_DATA>) -> (MainDevice<'static>, PduLink) {
    let (tx, rx, pdu_loop) = storage.try_split().expect("split once");
    let socket = RawSocket::open(&iface()).expect("open the interface (root?)");
    let md = sead_test_support::esc::main_device(
        pdu_loop,
        sead_test_support::esc::timeouts(Duration::from_millis(100)),
        100,
    );
    (md, PduLink::new(socket, tx, rx))
}

fn percentile(sorted: &[u64], p: f64) -> u64 {
    sorted[((sorted.len() - 1) as f64 * p) as usize]
}

#[test]
fn scan_sdo_op_process_data_and_watchdog_over_veth() {
    static STORAGE: PduStorage<FRAMES, FRAME_DATA> = PduStorage::new();
    let (md, mut link) = main_device(&STORAGE);
    let group = run!(
        link,
        md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(ethercat_now)
    )
    .expect("init");
    assert_eq!(group.len(), 1);
    {
        let sd = group.subdevice(&md, 0).expect("subdevice 0");
        assert_eq!(sd.name(), ORDER);
        assert_eq!(
            run!(link, sd.description())
                .expect("description")
                .as_deref(),
            Some(NAME)
        );
        let id = sd.identity();
        assert_eq!(id.product_id, IDENTITY.product_code);
        // The SII identity is the object dictionary's 0x1018.
        let mut od = |sub: u8| run!(link, sd.sdo_read::<u32>(0x1018, sub)).expect("0x1018");
        assert_eq!(
            (id.vendor_id, id.product_id, id.revision, id.serial),
            (od(1), od(2), od(3), od(4))
        );
        let mut sii = [0u8; 16];
        run!(link, sd.eeprom_read_raw(&md, 0x0008, &mut sii)).expect("SII read");
        assert_eq!(
            u32::from_le_bytes(sii[4..8].try_into().unwrap()),
            IDENTITY.product_code
        );
        // The mapping read back by SDO.
        assert_eq!(run!(link, sd.sdo_read::<u16>(0x1C12, 1)), Ok(0x1600));
        assert_eq!(run!(link, sd.sdo_read::<u32>(0x1600, 2)), Ok(0x6071_0010));
        assert_eq!(run!(link, sd.sdo_read::<u8>(0x1C13, 0)), Ok(2));
        run!(link, sd.sdo_write(0x6060, 0, MODE_CST)).expect("CST");
        assert_eq!(run!(link, sd.sdo_read::<i8>(0x6061, 0)), Ok(MODE_CST));
        match run!(link, sd.sdo_read::<u32>(0x2FFF, 0)) {
            Err(Error::Mailbox(MailboxError::Aborted { code, .. })) => {
                assert_eq!(u32::from(code), 0x0602_0000)
            }
            other => panic!("expected an abort, got {other:?}"),
        }
    }
    let group = run!(link, group.into_op(&md)).expect("OP");

    // Process data at 1 kHz for 2 s: every cycle answered with working counter 3.
    let cycles = 2000usize;
    let steps = [
        Command::Shutdown,
        Command::SwitchOn,
        Command::EnableOperation,
    ];
    let mut rtt = Vec::with_capacity(cycles);
    let mut wkc_errors = 0;
    let start = Instant::now();
    for k in 0..cycles {
        {
            let sd = group.subdevice(&md, 0).expect("subdevice 0");
            let mut io = sd.io_raw_mut();
            let o = io.outputs();
            o[0..2].copy_from_slice(&steps[(k / 10).min(2)].controlword().to_le_bytes());
            o[2..4].copy_from_slice(&250i16.to_le_bytes());
        }
        let t0 = Instant::now();
        match run!(link, group.tx_rx(&md)) {
            Ok(r) if r.working_counter == 3 => {}
            _ => wkc_errors += 1,
        }
        rtt.push(t0.elapsed().as_nanos() as u64);
        let next = start + Duration::from_millis(k as u64 + 1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    rtt.sort_unstable();
    eprintln!(
        "veth process data: {cycles} cycles, round trip p50 {} µs, p99 {} µs, max {} µs, {wkc_errors} working-counter errors",
        percentile(&rtt, 0.5) / 1000,
        percentile(&rtt, 0.99) / 1000,
        rtt[rtt.len() - 1] / 1000
    );
    assert_eq!(wkc_errors, 0);
    {
        let sd = group.subdevice(&md, 0).expect("subdevice 0");
        let io = sd.io_raw();
        let i = io.inputs();
        assert_eq!(
            Cia402State::from_statusword(u16::from_le_bytes([i[0], i[1]])),
            Some(Cia402State::OperationEnabled)
        );
        let torque = i16::from_le_bytes([i[2], i[3]]);
        assert!(
            (150..=300).contains(&torque),
            "torque actual {torque} ‰ follows the 250 ‰ target"
        );
    }

    // The MainDevice stops sending process data: the SubDevice's SM watchdog (100 ms) takes it out of OP.
    std::thread::sleep(Duration::from_millis(250));
    let sd = group.subdevice(&md, 0).expect("subdevice 0");
    match run!(link, sd.status()) {
        Err(Error::SubDevice(code)) => assert_eq!(u16::from(code), 0x001B),
        other => panic!("expected the SM watchdog code, got {other:?}"),
    }
    // SAFE-OP inputs stay live: the drive is no longer enabled and its torque falls to zero.
    let mut resp = run!(link, group.tx_rx(&md)).expect("tx_rx");
    for _ in 0..50 {
        std::thread::sleep(Duration::from_millis(1));
        resp = run!(link, group.tx_rx(&md)).expect("tx_rx");
    }
    assert_eq!(resp.subdevice_states[0], SubDeviceState::SafeOp);
    let io = sd.io_raw();
    let i = io.inputs();
    assert_eq!(
        i16::from_le_bytes([i[2], i[3]]),
        0,
        "torque actual dropped to zero"
    );
    let state = Cia402State::from_statusword(u16::from_le_bytes([i[0], i[1]]));
    assert!(
        state.is_some_and(|s| s != Cia402State::OperationEnabled),
        "drive state {state:?}"
    );
}
