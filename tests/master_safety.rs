//! The drive supervises sead, and the lifecycle faults recover without a restart: `ControlCycle` over
//! `CanActuators<SimBus>` (config/sim.toml, lockstep, 1 ms per cycle) against the simulated drive's own
//! supervision and injected faults. Each fault test measures, on the simulator's clock, the cycles from
//! the fault to a zero torque command, to zero torque at the drive (its torque actual), and to the drive
//! out of operation enabled, and prints them (`cargo test --test master_safety -- --nocapture`).

use core::time::Duration;

use sead::io::actuator::{ActuatorIo, Axis};
use sead::io::can::{Bus, CanFrame};
use sead::io::can_actuators::CanActuators;
use sead::io::canopen::NodeId;
use sead::io::canopen::master::{DriveMaster, Release};
use sead::io::canopen::nmt::{NmtCommand, NmtTarget, encode_nmt};
use sead::io::canopen::sdo::ObjAddr;
use sead::io::canopen::sdo_client::SdoDone;
use sead::io::cia402::Cia402State;
use sead::rt::channels::{Channels, Sample};
use sead::rt::command::Command;
use sead::rt::cycle::ControlCycle;
use sead::rt::supervisor::{Fault, State};
use sead::service::app::can_actuators;
use sead::service::config::Settings;
use sead::service::simulated::sim_params;
use sead::sim::SimBus;
use sead::sim::consumer::ConsumerState;
use sead::sim::faults::{DelayConfig, FaultsConfig, RebootConfig, WindowConfig};

const MS: u64 = 1_000_000;

fn settings() -> Settings {
    Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml")
}

/// Moves 50 µs per reading: a collect phase waiting for a frame that never comes ends after a few readings.
fn ticking() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static T: AtomicU64 = AtomicU64::new(0);
    T.fetch_add(50_000, Ordering::Relaxed)
}

type Io = CanActuators<SimBus>;

struct Rig {
    c: ControlCycle<Io>,
    ch: Channels,
    k: u64,
    next_id: u64,
}

impl Rig {
    fn new(faults: FaultsConfig) -> Self {
        let s = settings();
        let bus = SimBus::new(&sim_params(&s, 1, faults)).expect("sim");
        let io = can_actuators(bus, &s, ticking).expect("actuators");
        Self {
            c: ControlCycle::new(io, &s).expect("cycle"),
            ch: Channels::new(64),
            k: 0,
            next_id: 1,
        }
    }

    fn step(&mut self) -> Sample {
        let s = self.c.step(self.k * MS, false, &self.ch);
        self.k += 1;
        s
    }

    fn run(&mut self, n: u64) -> Vec<Sample> {
        (0..n).map(|_| self.step()).collect()
    }

    fn bus(&self) -> &SimBus {
        self.c.io().bus()
    }

    fn master(&mut self) -> &mut DriveMaster {
        self.c.io_mut().master_mut()
    }

    fn drive_state(&self) -> Cia402State {
        self.bus().node().power_state()
    }

    fn torque_actual(&self) -> i16 {
        self.bus().node().torque_actual_permille()
    }

    /// Sends a command and steps until its ack (at most `max` cycles); the ack's result.
    fn command(&mut self, command: Command, max: u64) -> Result<(), String> {
        let id = self.next_id;
        self.next_id += 1;
        self.ch
            .queue(id, sead::rt::lease::LOCAL, 0, command)
            .expect("command queue");
        for _ in 0..max {
            self.step();
            if let Some(a) = self.ch.acks.pop() {
                assert_eq!(a.id, id);
                return a.result.map(|_| ()).map_err(|e| e.to_string());
            }
        }
        panic!("no ack for {command:?} within {max} cycles");
    }

    /// An SDO upload through the running master.
    fn upload(&mut self, index: u16, sub: u8) -> u32 {
        let now = self.k * MS;
        self.master()
            .sdo_mut()
            .expect("master running")
            .start_upload(ObjAddr::new(index, sub), now)
            .expect("start upload");
        for _ in 0..50 {
            self.step();
            if let Some(r) = self.master().sdo_mut().expect("running").take_result() {
                assert!(matches!(r, Ok(SdoDone::Uploaded { .. })), "{r:?}");
                let d = self.master().sdo_mut().expect("running").data();
                let mut b = [0u8; 4];
                b[..d.len().min(4)].copy_from_slice(&d[..d.len().min(4)]);
                return u32::from_le_bytes(b);
            }
        }
        panic!("no SDO answer for {index:#06x}:{sub}");
    }

    fn enabled_with_torque(&mut self) {
        for _ in 0..3000 {
            let s = self.step();
            if s.state == State::Enabled && self.k > 2000 && s.cmd_nm != 0.0 {
                return;
            }
        }
        panic!("not enabled with torque: {:?}", self.c.state());
    }
}

/// Cycles from the first one that shows `cause` to: a zero command, zero torque at the drive, the drive out
/// of operation enabled. Steps at most `max` cycles.
#[derive(Debug)]
#[allow(dead_code)] // printed
struct Timing {
    zero_command: u64,
    zero_torque: u64,
    drive_off: u64,
}

fn measure(r: &mut Rig, cause: Fault, max: u64) -> Timing {
    let mut start = None;
    let (mut zc, mut zt, mut off) = (None, None, None);
    for _ in 0..max {
        let s = r.step();
        let k = r.k - 1;
        if start.is_none() && s.state.fault() == Some(cause) {
            start = Some(k);
        }
        let Some(t0) = start else { continue };
        if zc.is_none() && s.cmd_nm == 0.0 {
            zc = Some(k - t0);
        }
        if zt.is_none() && r.torque_actual() == 0 {
            zt = Some(k - t0);
        }
        if off.is_none() && r.drive_state() != Cia402State::OperationEnabled {
            off = Some(k - t0);
        }
        if zc.is_some() && zt.is_some() && off.is_some() {
            break;
        }
    }
    assert!(
        start.is_some(),
        "fault {} never showed: {:?}",
        cause.name(),
        r.c.state()
    );
    Timing {
        zero_command: zc.expect("zero command"),
        zero_torque: zt.expect("zero torque at the drive"),
        drive_off: off.expect("drive out of operation enabled"),
    }
}

/// `reset` then `enable`: enabled again in operation enabled with torque, same process.
fn reset_and_enable(r: &mut Rig) {
    assert_eq!(r.command(Command::Reset, 500), Ok(()), "reset");
    assert_eq!(r.c.state(), State::Disabled);
    // No climbing back without an explicit enable.
    r.run(300);
    assert_ne!(r.drive_state(), Cia402State::OperationEnabled);
    assert_eq!(r.command(Command::Enable, 10), Ok(()), "enable");
    for _ in 0..1000 {
        let s = r.step();
        if r.drive_state() == Cia402State::OperationEnabled && s.cmd_nm != 0.0 {
            // The drive supervises the master again.
            assert!(
                matches!(r.bus().node().consumer(), ConsumerState::Active { .. }),
                "{:?}",
                r.bus().node().consumer()
            );
            return;
        }
    }
    panic!(
        "not enabled again: {:?}, drive {:?}",
        r.c.state(),
        r.drive_state()
    );
}

#[test]
fn start_up_configures_the_drive_to_supervise_sead_and_clamp_torque() {
    let mut r = Rig::new(FaultsConfig::default());
    r.enabled_with_torque();
    let s = settings();
    let consumer = r.upload(0x1016, 1);
    assert_eq!(
        consumer,
        0x7F << 16 | u32::from(s.first().drive.master_timeout_ms)
    );
    assert_eq!(r.upload(0x6007, 0) as u16 as i16, 3, "0x6007 quick stop");
    assert_eq!(r.upload(0x605A, 0) as u16 as i16, 2);
    assert_eq!(r.upload(0x605E, 0) as u16 as i16, 0);
    let permille =
        (s.first().limits.torque_nm / s.first().drive.rated_torque_nm * 1000.0).round() as u32;
    assert_eq!(u32::from(s.first().drive.limit_permille), permille);
    assert_eq!(
        r.upload(0x6072, 0),
        permille,
        "the torque limit in per mille of rated"
    );
    assert_eq!(r.upload(0x6073, 0), permille);
    assert_eq!(
        r.upload(0x6087, 0),
        s.first().drive.torque_slope_permille_per_s(),
        "quick-stop slope"
    );
    assert!(matches!(
        r.bus().node().consumer(),
        ConsumerState::Active { .. }
    ));
    let id = r.c.io().master().status().identity.expect("identity read");
    assert_eq!((id.vendor_id, id.product_code), (0, 0x5EA0_0001));
    let fb = r.c.io().feedback(Axis::FIRST).drive.identity;
    assert_eq!(fb.map(|i| i.product_code), Some(0x5EA0_0001));
}

#[test]
fn a_silent_sead_leaves_the_drive_at_zero_torque_within_its_timeout_and_ramp() {
    let mut r = Rig::new(FaultsConfig::default());
    r.enabled_with_torque();
    assert_ne!(r.torque_actual(), 0);
    let s = settings();
    // The loop stops (killed, stalled): no cycle, no SYNC, no heartbeat; the drive's clock goes on.
    let killed_at = r.bus().now_ns();
    let (mut left, mut zero) = (None, None);
    for ms in 1..=1000u64 {
        r.c.io_mut().bus_mut().advance(Duration::from_millis(1));
        if left.is_none() && r.drive_state() != Cia402State::OperationEnabled {
            left = Some(ms);
        }
        if zero.is_none() && r.torque_actual() == 0 {
            zero = Some(ms);
        }
    }
    let (left, zero) = (left.expect("left operation"), zero.expect("zero torque"));
    let timeout = u64::from(s.first().drive.master_timeout_ms);
    let ramp = s.first().drive.quick_stop_ramp.as_millis() as u64;
    println!(
        "sead silent from {} ms: drive left operation enabled after {left} ms, torque zero after {zero} ms \
         (master_timeout_ms {timeout}, ramp {ramp} ms), drive now {:?}",
        killed_at / MS,
        r.drive_state()
    );
    assert!(
        left > timeout - 10 && left <= timeout + 1,
        "left after {left} ms"
    );
    assert!(zero <= timeout + ramp + 1, "zero torque after {zero} ms");
    assert_eq!(r.bus().node().stats().consumer_timeouts, 1);
    assert!(!matches!(
        r.drive_state(),
        Cia402State::OperationEnabled | Cia402State::QuickStopActive
    ));
}

#[test]
fn a_clean_stop_disables_then_releases_the_supervision_and_trips_nothing() {
    let mut r = Rig::new(FaultsConfig::default());
    r.enabled_with_torque();
    r.c.request_stop();
    let mut cycles = 0;
    while !r.c.drive_idle() {
        r.step();
        cycles += 1;
        assert!(cycles < 200, "stop not done");
    }
    assert_eq!(
        r.c.io().master().status().release,
        Release::Done { written: true }
    );
    assert_eq!(r.bus().node().consumer(), ConsumerState::Off);
    println!("clean stop: drive off and 0x1016:1 = 0 after {cycles} cycles");
    // Silence afterwards (the process exits): nothing trips.
    for _ in 0..1000 {
        r.c.io_mut().bus_mut().advance(Duration::from_millis(1));
    }
    assert_eq!(r.bus().node().stats().consumer_timeouts, 0);
    assert!(!r.bus().node().master_lost());
}

#[test]
fn drive_reboot_is_a_fault_and_reset_then_enable_recovers() {
    let mut r = Rig::new(FaultsConfig {
        drive_reboot: Some(RebootConfig {
            at_s: 2.5,
            down_s: 0.05,
        }),
        ..FaultsConfig::default()
    });
    r.enabled_with_torque();
    // While the drive is down its TPDO1 stops first (the first cause stays the status' fault); the boot-up
    // then tells the master the configuration is gone.
    let t = measure(&mut r, Fault::DriveFeedbackMissing, 2000);
    println!("drive reboot (power lost 50 ms): drive-feedback-missing first, {t:?}");
    r.run(200);
    assert_eq!(
        r.c.io().master().status().fault,
        Some(sead::io::canopen::master::DriveFault::Rebooted)
    );
    reset_and_enable(&mut r);
}

#[test]
fn nmt_reset_node_is_a_drive_reboot_and_reset_then_enable_recovers() {
    let mut r = Rig::new(FaultsConfig::default());
    r.enabled_with_torque();
    let node = NodeId::new(1).unwrap();
    r.c.io_mut()
        .bus_mut()
        .send(&encode_nmt(NmtCommand::ResetNode, NmtTarget::Node(node)))
        .unwrap();
    let t = measure(&mut r, Fault::DriveReboot, 500);
    println!("NMT reset node: {t:?}");
    assert_eq!(r.c.state().fault(), Some(Fault::DriveReboot));
    // Enable is refused until reset.
    assert!(r.command(Command::Enable, 10).is_err());
    reset_and_enable(&mut r);
}

#[test]
fn nmt_reset_communication_of_an_enabled_drive_is_taken_off_by_sdo() {
    let mut r = Rig::new(FaultsConfig::default());
    r.enabled_with_torque();
    let node = NodeId::new(1).unwrap();
    r.c.io_mut()
        .bus_mut()
        .send(&encode_nmt(
            NmtCommand::ResetCommunication,
            NmtTarget::Node(node),
        ))
        .unwrap();
    // The drive keeps operation enabled and its last torque, and takes no PDO in pre-operational.
    let t = measure(&mut r, Fault::DriveReboot, 500);
    println!("NMT reset communication: {t:?}");
    assert!(t.drive_off <= 10, "{t:?}");
    reset_and_enable(&mut r);
}

#[test]
fn drive_quick_stop_input_is_a_fault_and_the_master_does_not_walk_it_back() {
    let mut r = Rig::new(FaultsConfig {
        quick_stop: Some(WindowConfig {
            from_s: 2.5,
            to_s: Some(2.7),
        }),
        ..FaultsConfig::default()
    });
    r.enabled_with_torque();
    let t = measure(&mut r, Fault::DriveQuickStop, 1000);
    println!("drive quick-stop input: {t:?}");
    r.run(1000);
    assert_eq!(r.c.state().fault(), Some(Fault::DriveQuickStop));
    assert_ne!(r.drive_state(), Cia402State::OperationEnabled);
    reset_and_enable(&mut r);
}

#[test]
fn sto_is_a_fault_named_drive_sto_and_recovers_after_reset() {
    let mut r = Rig::new(FaultsConfig {
        sto: Some(WindowConfig {
            from_s: 2.5,
            to_s: Some(2.7),
        }),
        ..FaultsConfig::default()
    });
    r.enabled_with_torque();
    let t = measure(&mut r, Fault::DriveSto, 1000);
    println!("STO: {t:?}");
    assert!(!r.c.io().feedback(Axis::FIRST).drive.voltage_enabled);
    r.run(500);
    assert_eq!(r.c.state().fault(), Some(Fault::DriveSto));
    reset_and_enable(&mut r);
}

#[test]
fn tpdo1_missing_is_a_fault_and_recovers_after_reset() {
    let mut r = Rig::new(FaultsConfig {
        tpdo_stop: Some(WindowConfig {
            from_s: 2.5,
            to_s: Some(2.6),
        }),
        ..FaultsConfig::default()
    });
    r.enabled_with_torque();
    let t = measure(&mut r, Fault::DriveFeedbackMissing, 1000);
    println!(
        "TPDO1 missing ({} cycles): {t:?}",
        settings().first().drive.tpdo_missing_cycles
    );
    r.run(300);
    reset_and_enable(&mut r);
}

#[test]
fn sensor_board_reboot_is_a_fault_and_reset_rezeroes_the_deflection() {
    let mut r = Rig::new(FaultsConfig {
        sensor_reboot: Some(RebootConfig {
            at_s: 2.5,
            down_s: 0.0,
        }),
        ..FaultsConfig::default()
    });
    r.enabled_with_torque();
    let t = measure(&mut r, Fault::SensorReboot, 1000);
    println!("sensor board reboot: {t:?}");
    r.run(200);
    reset_and_enable(&mut r);
    // Enabled and tracking, no deflection fault from the lost encoder zero.
    let tail = r.run(1000);
    assert!(
        tail.iter().all(|s| s.state == State::Enabled),
        "{:?}",
        r.c.state()
    );
}

#[test]
fn a_late_sensor_frame_is_dropped_not_used_as_the_next_cycles_sample() {
    let mut r = Rig::new(FaultsConfig {
        delay_sensor: Some(DelayConfig {
            from_s: 2.5,
            to_s: None,
            delay_s: 0.0015,
        }),
        ..FaultsConfig::default()
    });
    r.enabled_with_torque();
    let t = measure(&mut r, Fault::SensorStale, 1000);
    let late = r.c.io().late_sensor_frames();
    println!("sensor frames 1.5 periods late: {late} dropped, {t:?}");
    assert!(late > 0);
}

/// A bus that rewrites the drive's TPDO1 statusword to an undefined pattern from SYNC `from` on.
struct Tamper {
    inner: SimBus,
    syncs: u64,
    from: u64,
}

impl Bus for Tamper {
    fn send(&mut self, frame: &CanFrame) -> Result<(), sead::io::can::BusError> {
        if frame.id() == 0x080 {
            self.syncs += 1;
        }
        self.inner.send(frame)
    }

    fn try_recv(&mut self) -> Result<Option<sead::io::can::Received>, sead::io::can::BusError> {
        let mut r = self.inner.try_recv()?;
        if self.syncs >= self.from
            && let Some(rx) = &mut r
            && let sead::io::can::BusEvent::Frame(f) = rx.event
            && f.id() == 0x181
        {
            let mut d = [0u8; 8];
            d.copy_from_slice(f.data());
            // Bits 0-3 and 5-6 as no CiA 402 state has them.
            d[0] = 0x0F | 0x20 | 0x40;
            rx.event = sead::io::can::BusEvent::Frame(CanFrame::new(0x181, &d).unwrap());
        }
        Ok(r)
    }

    fn wait(&mut self, timeout: Duration) -> Result<bool, sead::io::can::BusError> {
        self.inner.wait(timeout)
    }
}

#[test]
fn an_undefined_statusword_is_a_fault() {
    let s = settings();
    let bus = Tamper {
        inner: SimBus::new(&sim_params(&s, 1, FaultsConfig::default())).unwrap(),
        syncs: 0,
        from: 2500,
    };
    let io = can_actuators(bus, &s, ticking).unwrap();
    let mut c = ControlCycle::new(io, &s).unwrap();
    let ch = Channels::new(64);
    let mut start = None;
    let mut off = None;
    for k in 0..3000u64 {
        let smp = c.step(k * MS, false, &ch);
        if start.is_none() && smp.state.fault() == Some(Fault::DriveStatusUndefined) {
            start = Some(k);
            assert_eq!(smp.cmd_nm, 0.0);
        }
        if let Some(t0) = start
            && off.is_none()
            && c.io().bus().inner.node().power_state() != Cia402State::OperationEnabled
        {
            off = Some(k - t0);
        }
    }
    let t0 = start.expect("drive-status-undefined");
    println!(
        "undefined statusword from SYNC 2500: fault at cycle {t0}, zero command in that cycle, drive out of \
         operation enabled {} cycles later",
        off.expect("drive off")
    );
    assert_ne!(
        c.io().bus().inner.node().power_state(),
        Cia402State::OperationEnabled
    );
}

#[test]
fn the_runners_safe_stop_releases_the_drive_before_it_returns() {
    let mut r = Rig::new(FaultsConfig::default());
    r.enabled_with_torque();
    // The real loop body (sleeps on the monotonic grid; SimBus stays in lockstep), then its safe stop.
    let report = sead::rt::runner::run(
        &mut r.c,
        &r.ch,
        Duration::from_millis(1),
        sead::rt::runner::RunFor::Cycles(10),
        &mut || {},
    );
    assert!(report.stopped_safely, "{report:?}");
    assert_eq!(
        r.c.io().master().status().release,
        Release::Done { written: true }
    );
    assert_eq!(r.bus().node().consumer(), ConsumerState::Off);
}

/// A bus that hands back its own SYNC (as SocketCAN does with `receive_own`) and, ahead of it, a frame the
/// kernel received before the SYNC: a copy of this cycle's sensor frame (same counter) with a rail ADC
/// reading, as a board's late or stray frame would look to the counter alone.
struct EchoWithStale {
    inner: SimBus,
    queue: std::collections::VecDeque<sead::io::can::Received>,
    from_sync: u64,
    syncs: u64,
    /// This SYNC (counted from 1) never reaches the simulated node (its board and drive miss it).
    lost_sync: Option<u64>,
}

impl Bus for EchoWithStale {
    fn send(&mut self, frame: &CanFrame) -> Result<(), sead::io::can::BusError> {
        use sead::io::can::{BusEvent, Received};
        if !(frame.id() == 0x080 && self.lost_sync == Some(self.syncs + 1)) {
            self.inner.send(frame)?;
        }
        let mut answers = Vec::new();
        while let Some(r) = self.inner.try_recv()? {
            answers.push(r);
        }
        if frame.id() == 0x080 {
            self.syncs += 1;
            if self.syncs >= self.from_sync
                && let Some(BusEvent::Frame(s)) = answers
                    .iter()
                    .map(|r| r.event)
                    .find(|e| matches!(e, BusEvent::Frame(f) if f.id() == 0x120))
            {
                let mut d = [0u8; 8];
                d.copy_from_slice(s.data());
                // Spring ADC (bits 32..43 in the shipped layout) at the rail: implausible if used.
                d[4] = 0;
                d[5] &= 0xF0;
                self.queue.push_back(Received {
                    event: BusEvent::Frame(CanFrame::new(0x120, &d).unwrap()),
                    timestamp_ns: None,
                });
            }
            self.queue.push_back(Received {
                event: BusEvent::Frame(*frame),
                timestamp_ns: None,
            });
        }
        self.queue.extend(answers);
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<sead::io::can::Received>, sead::io::can::BusError> {
        Ok(self.queue.pop_front())
    }

    fn wait(&mut self, _: Duration) -> Result<bool, sead::io::can::BusError> {
        Ok(!self.queue.is_empty())
    }
}

fn run_with_stale_before_sync(echo: bool) -> (Option<Fault>, u64) {
    run_echo_bus(echo, 2500, None)
}

fn run_echo_bus(echo: bool, from_sync: u64, lost_sync: Option<u64>) -> (Option<Fault>, u64) {
    let s = settings();
    let bus = EchoWithStale {
        inner: SimBus::new(&sim_params(&s, 1, FaultsConfig::default())).unwrap(),
        queue: Default::default(),
        from_sync,
        syncs: 0,
        lost_sync,
    };
    let mut io = can_actuators(bus, &s, ticking).unwrap();
    if echo {
        io.expect_sync_echo();
    }
    let mut c = ControlCycle::new(io, &s).unwrap();
    let ch = Channels::new(64);
    let mut fault = None;
    for k in 0..3000u64 {
        let smp = c.step(k * MS, false, &ch);
        fault = fault.or(smp.state.fault());
    }
    (fault, c.io().late_sensor_frames())
}

#[test]
fn with_the_syncs_echo_a_frame_received_before_the_sync_is_not_this_cycles() {
    let (fault, late) = run_with_stale_before_sync(true);
    println!("with the SYNC echo: {late} frames dropped as late, fault {fault:?}");
    assert_eq!(fault, None);
    assert_eq!(late, 501);
    // The control: by the counter alone the stray frame passes for this cycle's and trips the sensor.
    let (fault, _) = run_with_stale_before_sync(false);
    assert_eq!(fault, Some(Fault::SensorOutOfRange));
}

#[test]
fn a_board_that_missed_a_sync_is_followed_and_its_counter_wrap_is_no_restart() {
    // From SYNC 2000 on the board counts one behind the SYNCs sent; its counter wraps at 255 several
    // times after that.
    let (fault, late) = run_echo_bus(true, u64::MAX, Some(2000));
    assert_eq!(fault, None, "{late} late");
}
