//! `sea-sim run` supervising its master over vcan0: this test is the master (a raw socket: SDO, NMT, RPDO1,
//! SYNC and the heartbeat 0x77F), configures the drive's consumer heartbeat and abort-connection reaction,
//! enables it with torque, then falls silent as a killed sead would (no SYNC, no heartbeat). The simulator
//! must leave operation enabled on its own clock and ramp the torque to zero. Timing in an emulated guest
//! is no measurement: the test's own clock only gives lower bounds; the times it checks are the ones the
//! simulator logs on its own clock (`state_since_ms`, `consumer_timed_out_ms`). Also: a clean stop trips
//! nothing, and the `--sto` / `--drive-reboot` flags show on the bus as a CiA 402 drive shows them.

use std::time::{Duration, Instant};

use sead::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use sead::io::can::{Bus, BusEvent, CanFrame};
use sead::io::canopen::NodeId;
use sead::io::canopen::emcy::Emcy;
use sead::io::canopen::nmt::{
    NmtCommand, NmtState, NmtTarget, encode_heartbeat, encode_nmt, encode_sync,
};
use sead::io::canopen::pdo::{Rpdo1, Tpdo1};
use sead::io::canopen::sdo::{Expedited, Initiate, ObjAddr, SdoAbort, SdoRequest, SdoResponse};
use sead::io::cia402::{Cia402State, Command as Cmd};
use sead_test_support::vcan::IFACE;

/// Generous for an emulated guest: it only stops a hung test.
const BOUND: Duration = Duration::from_secs(30);
/// Guest-sized consumer time: the test process itself can stall 100 ms and more in the guest.
const CONSUMER_MS: u16 = 400;
/// The test's heartbeat period (sead's default).
const HEARTBEAT: Duration = Duration::from_millis(10);
/// 0x6087: 1000 ‰ ramps to zero in 100 ms.
const SLOPE_PERMILLE_PER_S: u32 = 10_000;
const TORQUE_PERMILLE: i16 = 1000;

fn node() -> NodeId {
    NodeId::new(1).unwrap()
}

/// `sea-sim run` with its log captured (lines kept for the test, and echoed to stderr).
pub(crate) use sead_test_support::vcan::SeaSim as Sim;

/// `key=value` of a tracing line (value up to the next space).
pub(crate) fn field<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    let at = line.find(&format!(" {key}="))? + key.len() + 2;
    line[at..].split(' ').next()
}

pub(crate) fn field_ms(line: &str, key: &str) -> f64 {
    let v = field(line, key).unwrap_or_else(|| panic!("no {key} in {line}"));
    let v = v.trim_start_matches("Some(").trim_end_matches(')');
    v.parse().unwrap_or_else(|_| panic!("{key}={v} in {line}"))
}

/// The master side: one raw socket, the heartbeat kept on its own 10 ms grid while `beating`.
struct Master {
    bus: SocketCanBus,
    beating: bool,
    last_beat: Option<Instant>,
    emcys: Vec<(Instant, Emcy)>,
    last_tpdo: Option<Tpdo1>,
}

impl Master {
    fn open() -> Self {
        let options = SocketCanOptions {
            rx_buffer_bytes: Some(4 << 20),
            ..SocketCanOptions::default()
        };
        Self {
            bus: SocketCanBus::open(IFACE, &options).expect("open vcan0"),
            beating: true,
            last_beat: None,
            emcys: Vec::new(),
            last_tpdo: None,
        }
    }

    fn send(&mut self, f: &CanFrame) {
        self.bus.send(f).unwrap();
    }

    fn beat(&mut self) {
        if self.beating && self.last_beat.is_none_or(|t| t.elapsed() >= HEARTBEAT) {
            let hb = encode_heartbeat(NodeId::new(0x7F).unwrap(), NmtState::Operational);
            self.send(&hb);
            self.last_beat = Some(Instant::now());
        }
    }

    /// Receives for up to `timeout`, keeping EMCYs and TPDO1s; returns the first frame `want` accepts.
    fn recv_until(
        &mut self,
        timeout: Duration,
        want: impl Fn(&CanFrame) -> bool,
    ) -> Option<CanFrame> {
        let t = Instant::now();
        while t.elapsed() < timeout {
            self.beat();
            if !self.bus.wait(Duration::from_millis(1)).unwrap() {
                continue;
            }
            while let Some(r) = self.bus.try_recv().unwrap() {
                let BusEvent::Frame(f) = r.event else {
                    continue;
                };
                if f.id() == 0x081 {
                    self.emcys.push((Instant::now(), Emcy::decode(&f).unwrap()));
                }
                if f.id() == 0x181 {
                    self.last_tpdo = Some(Tpdo1::decode(&f).unwrap());
                }
                if want(&f) {
                    return Some(f);
                }
            }
        }
        None
    }

    fn sdo(&mut self, req: SdoRequest) -> SdoResponse {
        self.send(&req.to_frame(node()));
        let f = self
            .recv_until(BOUND, |f| f.id() == 0x581)
            .expect("an SDO response");
        SdoResponse::from_bytes(f.data()).unwrap()
    }

    fn read(&mut self, index: u16, sub: u8) -> Result<u32, SdoAbort> {
        let addr = ObjAddr::new(index, sub);
        sead_test_support::frames::uploaded(addr, self.sdo(SdoRequest::InitiateUpload { addr }))
    }

    fn write(&mut self, index: u16, sub: u8, data: &[u8]) {
        let addr = ObjAddr::new(index, sub);
        let init = Initiate::Expedited(Expedited::new(data).unwrap());
        match self.sdo(SdoRequest::InitiateDownload { addr, init }) {
            SdoResponse::InitiateDownload { addr: a } if a == addr => {}
            other => panic!("writing {index:#06x}:{sub}: {other:?}"),
        }
    }

    /// One cycle: RPDO1, SYNC, the TPDO1 it brings.
    fn cycle(&mut self, controlword: u16, target_torque: i16) -> Tpdo1 {
        let r = Rpdo1 {
            controlword,
            target_torque,
        };
        self.send(&r.encode(node()));
        self.send(&encode_sync());
        let f = self
            .recv_until(BOUND, |f| f.id() == 0x181)
            .expect("a TPDO1 after SYNC");
        Tpdo1::decode(&f).unwrap()
    }

    /// Consumer heartbeat on 0x7F, quick stop on its loss with option 2, the slope; each read back.
    fn supervise(&mut self) {
        let entry = (0x7Fu32 << 16) | u32::from(CONSUMER_MS);
        self.write(0x1016, 1, &entry.to_le_bytes());
        self.write(0x6007, 0, &3i16.to_le_bytes());
        self.write(0x605A, 0, &2i16.to_le_bytes());
        self.write(0x6087, 0, &SLOPE_PERMILLE_PER_S.to_le_bytes());
        assert_eq!(self.read(0x1016, 1), Ok(entry));
        assert_eq!(self.read(0x6007, 0), Ok(3));
        assert_eq!(self.read(0x605A, 0), Ok(2));
        assert_eq!(
            self.read(0x6072, 0),
            Ok(2760),
            "the drive's own torque limit"
        );
        assert_eq!(self.read(0x6087, 0), Ok(SLOPE_PERMILLE_PER_S));
    }

    /// CST, NMT start, the enable sequence, then `cycles` at the test torque.
    fn enable_and_run(&mut self, cycles: usize) -> Tpdo1 {
        self.write(0x6060, 0, &[10]);
        self.send(&encode_nmt(NmtCommand::Start, NmtTarget::Node(node())));
        for cmd in [Cmd::Shutdown, Cmd::SwitchOn, Cmd::EnableOperation] {
            self.cycle(cmd.controlword(), 0);
        }
        let mut t = self.cycle(Cmd::EnableOperation.controlword(), TORQUE_PERMILLE);
        for _ in 0..cycles {
            t = self.cycle(Cmd::EnableOperation.controlword(), TORQUE_PERMILLE);
        }
        t
    }

    fn state(&mut self) -> Option<Cia402State> {
        Cia402State::from_statusword(self.read(0x6041, 0).unwrap() as u16)
    }
}

#[test]
fn sea_sim_leaves_operation_enabled_on_its_own_clock_when_its_master_falls_silent() {
    let mut m = Master::open();
    let sim = Sim::start(&mut m.bus, &[]);
    m.supervise();
    let t = m.enable_and_run(300);
    assert_eq!(
        Cia402State::from_statusword(t.statusword),
        Some(Cia402State::OperationEnabled)
    );
    assert!(t.torque_actual > 900, "torque actual {}", t.torque_actual);
    assert!(m.emcys.is_empty(), "{:?}", m.emcys);
    // sead is killed: no SYNC, no RPDO, no heartbeat from here on.
    m.beating = false;
    let last_beat = m.last_beat.unwrap();
    let emcy = m
        .recv_until(BOUND, |f| f.id() == 0x081)
        .expect("an EMCY once the consumer time is over");
    let e = Emcy::decode(&emcy).unwrap();
    assert_eq!((e.code, e.register), (0x8130, 0x11));
    // A lower bound only (a stalled guest makes any upper bound meaningless on this clock).
    assert!(
        last_beat.elapsed() >= Duration::from_millis(u64::from(CONSUMER_MS)),
        "EMCY after {:?}",
        last_beat.elapsed()
    );
    // Without any SYNC the drive ramps to zero and goes to switch on disabled; SDO shows it.
    let t0 = Instant::now();
    while m.state() != Some(Cia402State::SwitchOnDisabled) {
        assert!(t0.elapsed() < BOUND, "still {:?}", m.state());
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(m.read(0x6077, 0), Ok(0), "torque actual");
    // SYNCs again (a new master): the TPDO1 says the same.
    let t = m.cycle(0, 0);
    assert_eq!(
        Cia402State::from_statusword(t.statusword),
        Some(Cia402State::SwitchOnDisabled)
    );
    assert_eq!(t.torque_actual, 0);
    let log = sim.stop();
    // On the simulator's clock: left operation enabled at the consumer deadline, zero torque and switch on
    // disabled one ramp (1000 ‰ at 10 000 ‰/s = 100 ms) later.
    let line = |state: &str| {
        log.iter()
            .find(|l| l.contains("drive state") && l.contains(&format!("cia402={state}")))
            .unwrap_or_else(|| panic!("no {state} in the log: {log:#?}"))
            .clone()
    };
    let off = line("SwitchOnDisabled");
    assert_eq!(field(&off, "master_lost"), Some("true"), "{off}");
    let deadline = field_ms(&off, "consumer_timed_out_ms");
    let ramp_ms = field_ms(&off, "state_since_ms") - deadline;
    assert!(
        (98.0..=102.0).contains(&ramp_ms),
        "ramp took {ramp_ms} ms: {off}"
    );
    // A simulator that was not stalled across the whole ramp also logged quick stop active, entered at
    // the deadline itself.
    if let Some(qs) = log
        .iter()
        .find(|l| l.contains("drive state") && l.contains("cia402=QuickStopActive"))
    {
        assert!(
            (field_ms(qs, "state_since_ms") - deadline).abs() < 1e-6,
            "{qs}"
        );
    }
    assert!(
        log.iter().any(|l| l.contains("consumer_timeouts=1")),
        "{log:#?}"
    );
}

#[test]
fn a_clean_stop_switches_the_consumer_off_and_trips_nothing() {
    let mut m = Master::open();
    let sim = Sim::start(&mut m.bus, &[]);
    m.supervise();
    m.enable_and_run(100);
    // sead's clean stop: disable, 0x1016:1 = 0, then stop the heartbeat.
    let t = m.cycle(Cmd::Shutdown.controlword(), 0);
    assert_eq!(
        Cia402State::from_statusword(t.statusword),
        Some(Cia402State::ReadyToSwitchOn)
    );
    m.write(0x1016, 1, &0u32.to_le_bytes());
    m.beating = false;
    // Five consumer times of silence.
    m.recv_until(Duration::from_millis(5 * u64::from(CONSUMER_MS)), |_| false);
    assert!(m.emcys.is_empty(), "{:?}", m.emcys);
    assert_eq!(m.state(), Some(Cia402State::ReadyToSwitchOn));
    let log = sim.stop();
    assert!(
        log.iter().any(|l| l.contains("consumer_timeouts=0")),
        "{log:#?}"
    );
    assert!(
        !log.iter().any(|l| l.contains("master_lost=true")),
        "{log:#?}"
    );
}

#[test]
fn sea_sim_fault_flags_sto_then_a_drive_reboot_show_on_the_bus() {
    let mut m = Master::open();
    // Lockstep: simulated time is SYNCs × 1 ms, so the faults come at fixed SYNC counts.
    let sim = Sim::start(
        &mut m.bus,
        &[
            "--sto",
            "from_s = 0.1, to_s = 0.2",
            "--drive-reboot",
            "at_s = 0.3, down_s = 0.01",
        ],
    );
    m.supervise();
    // 3 SYNCs of enabling, then SYNC 4 onwards at torque.
    m.enable_and_run(0);
    let mut syncs = 4u64;
    let mut words = Vec::new();
    while syncs < 299 {
        let t = m.cycle(Cmd::EnableOperation.controlword(), TORQUE_PERMILLE);
        syncs += 1;
        words.push((syncs, t.statusword));
    }
    let state = |w: u16| Cia402State::from_statusword(w);
    for &(s, w) in &words {
        if (100..200).contains(&s) {
            assert_ne!(
                state(w),
                Some(Cia402State::OperationEnabled),
                "SYNC {s}: {w:#06x}"
            );
            assert_eq!(w & 0x10, 0, "SYNC {s}: voltage enabled under STO: {w:#06x}");
        }
        if s < 100 && s > 5 {
            assert_eq!(state(w), Some(Cia402State::OperationEnabled), "SYNC {s}");
        }
    }
    // The drive left operation enabled by itself at SYNC 100; the master's "enable operation" alone does
    // not bring it back (it needs the whole sequence again).
    assert_eq!(
        state(words.last().unwrap().1),
        Some(Cia402State::SwitchOnDisabled)
    );
    // SYNC 300: the drive loses power; it boots 10 ms later with its defaults, pre-operational.
    m.send(&encode_sync());
    let boot = (1..=20).find_map(|_| {
        m.send(&encode_sync());
        m.recv_until(Duration::from_millis(200), |f| {
            f.id() == 0x701 && f.data() == [0]
        })
    });
    assert!(boot.is_some(), "no boot-up message after the reboot");
    assert_eq!(m.read(0x1016, 1), Ok(0), "consumer heartbeat back to off");
    assert_eq!(m.read(0x6060, 0), Ok(0), "no mode");
    assert_eq!(
        m.read(0x6007, 0),
        Ok(1),
        "abort connection option at its default"
    );
    assert_eq!(m.state(), Some(Cia402State::SwitchOnDisabled));
    // Pre-operational: a SYNC brings the sensor frame but no TPDO1.
    m.last_tpdo = None;
    m.send(&encode_sync());
    assert!(
        m.recv_until(Duration::from_millis(500), |f| f.id() == 0x120)
            .is_some()
    );
    m.recv_until(Duration::from_millis(200), |_| false);
    assert!(m.last_tpdo.is_none());
    let log = sim.stop();
    assert!(
        log.iter().any(|l| l.contains("cia402=SwitchOnDisabled")),
        "{log:#?}"
    );
}
