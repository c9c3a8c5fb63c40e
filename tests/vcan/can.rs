//! The project's CANopen master against `sea-sim run` (a child process) over vcan0: the same scenarios as
//! tests/sim_master.rs, through real sockets and the kernel. The master side runs on real monotonic time;
//! the simulator runs lockstep, so its plant advances one period per SYNC whatever the guest's speed.

use sead_test_support::harness as sim_harness;

use std::process::Command;
use std::time::{Duration, Instant};

use sead::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use sead::io::can::{Bus, BusEvent, CanErrorKind};
use sead::io::canopen::master::{DriveConfig, DriveFault, MasterPhase};
use sead::io::canopen::nmt::encode_sync;
use sead::io::canopen::sdo::{ObjAddr, SdoAbort};
use sead::io::canopen::sdo_client::SdoError;
use sead::io::cia402::Cia402State;
use sead_test_support::vcan::{IFACE, SeaSim};
use sim_harness::Rig;

/// Generous for an emulated guest (15-20x slower than the host): it only stops a hung test.
const RUN_BOUND: Duration = Duration::from_secs(30);
/// How long a cycle waits for the simulator's answers to go quiet.
const SETTLE: Duration = Duration::from_millis(3);

/// The master's socket, with room for the frames that pile up while the guest stalls this process.
fn open() -> SocketCanBus {
    let options = SocketCanOptions {
        rx_buffer_bytes: Some(4 << 20),
        ..SocketCanOptions::default()
    };
    SocketCanBus::open(IFACE, &options).expect("open vcan0")
}

/// Opens the master's socket, then starts the simulator (lockstep unless told `--free-run`).
fn start(extra: &[&str]) -> (SeaSim, SocketCanBus) {
    let mut bus = open();
    let sim = SeaSim::start(&mut bus, extra);
    (sim, bus)
}

/// The master's timeouts sized for an emulated guest on a loaded host, where a process can stall for
/// 100 ms and more: the defaults (150 ms heartbeat, 100 ms SDO) would trip on the machine, not the drive.
fn guest_config() -> DriveConfig {
    DriveConfig {
        enable_on_start: true,
        heartbeat_producer_ms: 100,
        heartbeat_timeout_ns: 1_000_000_000,
        sdo_timeout_ns: 1_000_000_000,
        transition_timeout_ns: 2_000_000_000,
        ..DriveConfig::default()
    }
}

fn rig(bus: SocketCanBus) -> Rig<SocketCanBus> {
    Rig::new(bus, guest_config())
}

/// Runs until the drive is torque-enabled; on failure says where the master got stuck.
fn enable(r: &mut Rig<SocketCanBus>, clock: &Clock) {
    if run_until(r, clock, enabled).is_none() {
        panic!("not enabled within {RUN_BOUND:?}: {:?}", r.master.status());
    }
}

struct Clock(Instant);

impl Clock {
    fn now(&self) -> u64 {
        self.0.elapsed().as_nanos() as u64
    }
}

/// Control cycles, each one SYNC and a settle, until `done` (returns its time) or the run bound.
fn run_until(
    r: &mut Rig<SocketCanBus>,
    clock: &Clock,
    done: impl Fn(&Rig<SocketCanBus>) -> bool,
) -> Option<u64> {
    let t = Instant::now();
    while t.elapsed() < RUN_BOUND {
        let now = clock.now();
        r.cycle(now, SETTLE);
        if done(r) {
            return Some(now);
        }
    }
    None
}

fn enabled(r: &Rig<SocketCanBus>) -> bool {
    r.master.status().torque_enabled
}

#[test]
fn master_brings_sea_sim_to_operation_enabled_in_cst() {
    let (_sim, bus) = start(&[]);
    let clock = Clock(Instant::now());
    let mut r = rig(bus);
    enable(&mut r, &clock);
    let s = r.master.status();
    assert_eq!(s.phase, MasterPhase::Running);
    assert_eq!(s.state, Some(Cia402State::OperationEnabled));
    assert_eq!(s.rated_torque_nm, Some(0.05));
    // 0x6061 was checked by the master's start-up (Expect step); read it once more over SDO.
    let now = clock.now();
    r.master
        .sdo_mut()
        .unwrap()
        .start_upload(ObjAddr::new(0x6061, 0), now)
        .unwrap();
    let res = wait_sdo(&mut r, &clock);
    assert!(res.is_ok(), "{res:?}");
    assert_eq!(r.master.sdo_mut().unwrap().data(), &[10]);
    // Torque reaches the drive and comes back as torque actual.
    r.master.set_target_torque_nm(0.02);
    run_until(&mut r, &clock, |r| {
        (r.master.status().torque_actual_nm - 0.02).abs() < 1e-3
    })
    .expect("torque actual follows the target");
}

#[test]
fn free_running_sea_sim_enables_and_follows_the_torque() {
    let (_sim, bus) = start(&["--free-run"]);
    let clock = Clock(Instant::now());
    let mut r = rig(bus);
    enable(&mut r, &clock);
    r.master.set_target_torque_nm(-0.01);
    run_until(&mut r, &clock, |r| {
        (r.master.status().torque_actual_nm + 0.01).abs() < 1e-3
    })
    .expect("torque actual follows the target");
    assert_eq!(r.sensors.stats().lost, 0);
}

fn wait_sdo(r: &mut Rig<SocketCanBus>, clock: &Clock) -> Result<(), SdoError> {
    let t = Instant::now();
    while t.elapsed() < RUN_BOUND {
        r.cycle(clock.now(), SETTLE);
        if let Some(res) = r.master.sdo_mut().unwrap().take_result() {
            return res.map(|_| ());
        }
    }
    panic!("no SDO result");
}

fn abort_of(res: Result<(), SdoError>) -> SdoAbort {
    match res {
        Err(SdoError::Aborted { abort, .. }) => abort,
        other => panic!("expected an abort, got {other:?}"),
    }
}

#[test]
fn sdo_reads_and_writes_with_correct_abort_codes() {
    let (_sim, bus) = start(&[]);
    let clock = Clock(Instant::now());
    let mut r = rig(bus);
    enable(&mut r, &clock);
    let upload = |r: &mut Rig<SocketCanBus>, index, sub| {
        let now = clock.now();
        let sdo = r.master.sdo_mut().unwrap();
        sdo.start_upload(ObjAddr::new(index, sub), now).unwrap();
        wait_sdo(r, &clock)
    };
    upload(&mut r, 0x1000, 0).unwrap();
    assert_eq!(
        r.master.sdo_mut().unwrap().data(),
        &0x0002_0192u32.to_le_bytes()
    );
    assert_eq!(abort_of(upload(&mut r, 0x2000, 0)), SdoAbort::NoSuchObject);
    assert_eq!(
        abort_of(upload(&mut r, 0x1018, 9)),
        SdoAbort::NoSuchSubIndex
    );
    let download = |r: &mut Rig<SocketCanBus>, index, sub, data: &[u8]| {
        let now = clock.now();
        let sdo = r.master.sdo_mut().unwrap();
        sdo.start_download(ObjAddr::new(index, sub), data, now)
            .unwrap();
        wait_sdo(r, &clock)
    };
    download(&mut r, 0x6072, 0, &900u16.to_le_bytes()).unwrap();
    assert_eq!(
        abort_of(download(&mut r, 0x6041, 0, &[0, 0])),
        SdoAbort::ReadOnly
    );
    assert_eq!(
        abort_of(download(&mut r, 0x6060, 0, &[1])),
        SdoAbort::InvalidValue
    );
    assert_eq!(
        abort_of(download(&mut r, 0x6040, 0, &[0; 4])),
        SdoAbort::LengthMismatch
    );
    assert!(enabled(&r));
}

#[test]
fn heartbeat_loss_is_detected_within_its_timeout() {
    // Lockstep simulated time: the heartbeat stops after 300 SYNCs. The master's timeout is generous
    // against the guest's scheduling stalls (a loaded 2-core host under TCG), the check exact against it.
    let (_sim, bus) = start(&["--heartbeat-loss", "from_s = 0.3"]);
    let clock = Clock(Instant::now());
    let cfg = guest_config();
    let mut r = Rig::new(bus, cfg);
    let mut longest_cycle = 0u64;
    let mut detected = None;
    let t = Instant::now();
    while t.elapsed() < 4 * RUN_BOUND {
        let now = clock.now();
        r.cycle(now, SETTLE);
        longest_cycle = longest_cycle.max(clock.now() - now);
        if r.master.status().fault == Some(DriveFault::HeartbeatLost) {
            detected = Some(now);
            break;
        }
    }
    let detected = detected.expect("heartbeat loss detected");
    assert!(
        r.syncs > 300,
        "declared lost after {} SYNCs, before the loss",
        r.syncs
    );
    // Beats handled before the master's poll of the detecting cycle.
    let last_beat = r
        .traffic
        .iter()
        .filter(|t| !t.sent && t.frame.id() == 0x701 && t.t_ns < detected)
        .map(|t| t.t_ns)
        .max()
        .expect("heartbeats before the loss");
    let late = detected - last_beat;
    eprintln!(
        "heartbeat: declared lost {late} ns after the last beat; cycles up to {longest_cycle} ns"
    );
    assert!(
        late >= cfg.heartbeat_timeout_ns,
        "declared lost {late} ns after the last beat"
    );
    assert!(
        late <= cfg.heartbeat_timeout_ns + 2 * longest_cycle,
        "declared lost {late} ns after the last beat (cycles up to {longest_cycle} ns)"
    );
    assert!(!r.master.status().torque_enabled);
}

/// Counts of one id in a candump log: sea-sim logs every frame it reads and every frame it sends.
fn count_id(log: &str, id: u32) -> u64 {
    sead::io::can::candump::read_log(log)
        .filter(|l| matches!(l, Ok(r) if matches!(r.event, BusEvent::Frame(f) if f.id() == id)))
        .count() as u64
}

#[test]
fn sensor_stream_at_1khz_decodes_without_loss() {
    // Two losses are told apart: SYNCs the kernel drops on the way to a stalled sea-sim (the machine's;
    // counted from sea-sim's own log), and sensor frames lost between sea-sim and the decoder (the code's,
    // and the transport back; must be none). Both sockets have large receive buffers to ride out stalls.
    let dump = std::env::temp_dir().join("sead-sea-sim-sensor-stream.log");
    let dump_arg = dump.to_str().unwrap().to_owned();
    let (sim, mut bus) = start(&["--candump", &dump_arg]);
    let layout = sead::io::sensor::SensorLayout::from_dbc(sead::io::sensor::SHIPPED_DBC).unwrap();
    let mut decoder =
        sead::io::sensor::SensorDecoder::new(layout, sim_harness::sensor_params()).unwrap();
    const N: u64 = 2000;
    let start = Instant::now();
    let mut sent = 0u64;
    let mut late = 0u64;
    let drain = |bus: &mut SocketCanBus, decoder: &mut sead::io::sensor::SensorDecoder| {
        while let Some(r) = bus.try_recv().unwrap() {
            if let BusEvent::Frame(f) = r.event
                && decoder.is_sensor_frame(&f)
            {
                decoder.decode(&f).expect("a valid sensor frame");
            }
        }
    };
    // SYNC on an absolute 1 ms grid, reading in between.
    while sent < N {
        let due = start + Duration::from_millis(sent);
        let now = Instant::now();
        if now >= due {
            if now - due > Duration::from_millis(1) {
                late += 1;
            }
            bus.send(&encode_sync()).unwrap();
            sent += 1;
        } else {
            bus.wait(due - now).unwrap();
        }
        drain(&mut bus, &mut decoder);
    }
    // Stopping sea-sim flushes its log; every frame it sent is on the bus by then.
    drop(sim);
    let log = std::fs::read_to_string(&dump).unwrap();
    let (syncs_in, sensor_out) = (count_id(&log, 0x080), count_id(&log, 0x120));
    let t = Instant::now();
    while decoder.stats().accepted < sensor_out && t.elapsed() < RUN_BOUND {
        bus.wait(Duration::from_millis(10)).unwrap();
        drain(&mut bus, &mut decoder);
    }
    let s = decoder.stats();
    eprintln!(
        "sensor stream: {N} SYNCs in {:?}, {late} sent more than 1 ms behind the grid; sea-sim read \
         {syncs_in} and sent {sensor_out} sensor frames; {} decoded",
        start.elapsed(),
        s.accepted
    );
    // sea-sim answers every SYNC it reads with one sample, and the decoder gets each of them in order.
    assert_eq!(sensor_out, syncs_in);
    assert_eq!(s.accepted, sensor_out);
    assert_eq!(
        (s.lost, s.repeated, s.malformed, s.out_of_range),
        (0, 0, 0, 0)
    );
    // The machine may drop a few SYNCs to a stalled guest process, not the stream.
    assert!(
        syncs_in * 10 >= N * 9,
        "only {syncs_in} of {N} SYNCs reached sea-sim"
    );
}

#[test]
fn error_frames_from_sea_sim_are_reported() {
    let dump = std::env::temp_dir().join("sead-sea-sim-error-frames.log");
    let dump_arg = dump.to_str().unwrap().to_owned();
    let (sim, bus) = start(&[
        "--error-frames",
        "at_s = 0.05, count = 3, kind = \"error-passive\"",
        "--candump",
        &dump_arg,
    ]);
    let clock = Clock(Instant::now());
    let mut r = rig(bus);
    run_until(&mut r, &clock, |r| r.bus_errors.len() >= 3).expect("three error frames");
    // Let stragglers in: exactly three.
    for _ in 0..20 {
        r.cycle(clock.now(), SETTLE);
    }
    assert_eq!(r.bus_errors, vec![CanErrorKind::ErrorPassive; 3]);
    assert_eq!(r.master.status().bus_warnings, 3);
    // sea-sim's own candump log (flushed at SIGTERM) has them too, in the can-utils error-frame form.
    drop(sim);
    let text = std::fs::read_to_string(&dump).unwrap();
    let events: Vec<BusEvent> = sead::io::can::candump::read_log(&text)
        .map(|l| l.unwrap().event)
        .collect();
    let errors = events
        .iter()
        .filter(|e| **e == BusEvent::Error(CanErrorKind::ErrorPassive))
        .count();
    assert_eq!(errors, 3);
    let syncs = events
        .iter()
        .filter(|e| matches!(e, BusEvent::Frame(f) if f.id() == 0x080))
        .count();
    assert_eq!(syncs as u64, r.syncs);
    assert!(
        text.contains(" 20000004#0030"),
        "error frame line as candump writes it"
    );
}

#[test]
fn canplayer_replays_the_recorded_log_onto_vcan0() {
    let log = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/enable_run_fault_reset.log"
    );
    let text = std::fs::read_to_string(log).unwrap();
    let expected: Vec<_> = sead::io::can::candump::read_log(&text)
        .map(|r| r.unwrap().event)
        .collect();
    let mut bus = open();
    let mut player = Command::new("canplayer")
        .args(["-I", log, "vcan0=vcan0"])
        .spawn()
        .expect("canplayer (can-utils) on PATH");
    let mut got = Vec::new();
    let t = Instant::now();
    while got.len() < expected.len() && t.elapsed() < RUN_BOUND {
        bus.wait(Duration::from_millis(50)).unwrap();
        while let Some(r) = bus.try_recv().unwrap() {
            got.push(r.event);
        }
    }
    assert!(player.wait().unwrap().success());
    assert_eq!(got, expected);
}
