//! The simulated drive's safety behaviour, frame by frame over `SimBus` (lockstep, simulated clock): the
//! consumer heartbeat that supervises the master and its 0x6007 reaction on the node's own clock (no SYNC
//! needed), the quick-stop and fault-reaction ramps at 0x6087, the drive's own limits 0x6072 / 0x6073, and
//! the lifecycle faults (drive reboot, NMT resets, STO, quick-stop input, sensor board reboot, TPDO1 stop,
//! bus-off, sensor frame id).

use sead_test_support::frames;

use core::time::Duration;

use frames::*;
use sead::io::can::{Bus, BusEvent};
use sead::io::canopen::nmt::{NmtCommand, NmtState};
use sead::io::canopen::pdo::Rpdo1;
use sead::io::canopen::sdo::SdoAbort;
use sead::io::cia402::{Cia402State, Command, sw};
use sead::io::sensor::{SHIPPED_DBC, SensorLayout};
use sead::sim::faults::{FaultsConfig, RebootConfig, WindowConfig};
use sead::sim::{SimBus, SimParams};

const MS: u64 = 1_000_000;

fn bus_with(faults: FaultsConfig) -> SimBus {
    let mut bus = SimBus::new(&SimParams {
        faults,
        ..SimParams::default()
    })
    .unwrap();
    drain(&mut bus);
    bus
}

fn window(from_s: f64, to_s: Option<f64>) -> Option<WindowConfig> {
    Some(WindowConfig { from_s, to_s })
}

/// What the master writes at start-up to be supervised: consumer heartbeat on `MASTER` with `time_ms`,
/// the abort-connection, quick-stop and fault-reaction options, the torque slope; each read back.
fn supervise(bus: &mut SimBus, time_ms: u16, abort: i16, quick_stop: i16, fault: i16, slope: u32) {
    let entry = (u32::from(MASTER) << 16) | u32::from(time_ms);
    write(bus, 0x1016, 1, &entry.to_le_bytes()).unwrap();
    write(bus, 0x6007, 0, &abort.to_le_bytes()).unwrap();
    write(bus, 0x605A, 0, &quick_stop.to_le_bytes()).unwrap();
    write(bus, 0x605E, 0, &fault.to_le_bytes()).unwrap();
    write(bus, 0x6087, 0, &slope.to_le_bytes()).unwrap();
    assert_eq!(read(bus, 0x1016, 1), Ok(entry));
    assert_eq!(read(bus, 0x6007, 0), Ok(u32::from(abort as u16)));
    assert_eq!(read(bus, 0x605A, 0), Ok(u32::from(quick_stop as u16)));
    assert_eq!(read(bus, 0x605E, 0), Ok(u32::from(fault as u16)));
    assert_eq!(read(bus, 0x6087, 0), Ok(slope));
}

/// `n` enabled cycles at `torque` ‰ with the master's heartbeat every 10 cycles; no EMCY meanwhile.
/// Returns the time of the last heartbeat on the bus's clock.
fn run_supervised(bus: &mut SimBus, n: usize, torque: i16) -> u64 {
    let mut last_hb = 0;
    for k in 0..n {
        if k % 10 == 0 {
            master_heartbeat(bus);
            last_hb = bus.now_ns();
        }
        let ev = cycle(bus, Some(run(torque)));
        assert!(emcys(&ev).is_empty(), "cycle {k}: {ev:?}");
    }
    last_hb
}

/// What one ms of silence (no SYNC, no heartbeat) shows.
#[derive(Debug)]
struct Ms {
    t_ns: u64,
    state: Cia402State,
    current_a: f64,
    events: Vec<BusEvent>,
}

fn silence(bus: &mut SimBus, ms: usize) -> Vec<Ms> {
    (0..ms)
        .map(|_| {
            bus.advance(Duration::from_millis(1));
            Ms {
                t_ns: bus.now_ns(),
                state: bus.node().power_state(),
                current_a: bus.node().current_command_a(),
                events: drain(bus),
            }
        })
        .collect()
}

fn emcy_times(trace: &[Ms]) -> Vec<(u64, u16, u8)> {
    trace
        .iter()
        .flat_map(|m| {
            emcys(&m.events)
                .into_iter()
                .map(|e| (m.t_ns, e.code, e.register))
        })
        .collect()
}

fn first_time(trace: &[Ms], state: Cia402State) -> Option<u64> {
    trace.iter().find(|m| m.state == state).map(|m| m.t_ns)
}

#[test]
fn master_heartbeat_loss_quick_stops_on_the_drives_clock_without_sync() {
    let mut bus = bus_with(FaultsConfig::default());
    // 50 ms consumer time, quick stop (3) with option 2 (ramp, then switch on disabled), 20 000 ‰/s.
    supervise(&mut bus, 50, 3, 2, 0, 20_000);
    enable(&mut bus);
    let last_hb = run_supervised(&mut bus, 300, 1000);
    let ev = cycle(&mut bus, Some(run(1000)));
    assert_eq!(tpdo(&ev).unwrap().torque_actual, 1000);
    let held_a = bus.node().current_command_a();
    let steps_before = bus.node().stats().plant_steps;
    let plant_before = bus.node().plant().state().current_a;
    assert!(plant_before > 0.9 * held_a);
    // sead is gone: no SYNC, no heartbeat, no RPDO. Only the simulator's clock runs.
    let trace = silence(&mut bus, 200);
    let deadline = last_hb + 50 * MS;
    assert_eq!(
        emcy_times(&trace),
        vec![(deadline, 0x8130, 0x11)],
        "one EMCY 0x8130 exactly at the consumer time"
    );
    for m in trace.iter().filter(|m| m.t_ns < deadline) {
        assert_eq!(m.state, Cia402State::OperationEnabled);
        assert_eq!(
            m.current_a, held_a,
            "the drive holds the last target meanwhile"
        );
    }
    assert_eq!(
        first_time(&trace, Cia402State::QuickStopActive),
        Some(deadline)
    );
    // 1000 ‰ at 20 000 ‰/s: 50 ms of ramp, then switch on disabled.
    let off = first_time(&trace, Cia402State::SwitchOnDisabled).expect("switch on disabled");
    assert!(
        (deadline + 48 * MS..=deadline + 51 * MS).contains(&off),
        "switch on disabled {} ms after the deadline",
        (off - deadline) as f64 / 1e6
    );
    // The drive's own record of when it got there: the grid time of the step that reached zero.
    assert_eq!(bus.node().state_since_ns(), off);
    let ramp: Vec<f64> = trace
        .iter()
        .filter(|m| m.t_ns >= deadline)
        .map(|m| m.current_a)
        .collect();
    assert!(ramp.windows(2).all(|w| w[1] <= w[0]), "monotone ramp");
    let halfway = trace.iter().find(|m| m.t_ns == deadline + 25 * MS).unwrap();
    assert!(
        (halfway.current_a / held_a - 0.48).abs() < 0.03,
        "halfway down: {}",
        halfway.current_a / held_a
    );
    assert!(
        trace
            .iter()
            .filter(|m| m.t_ns >= off)
            .all(|m| m.current_a == 0.0)
    );
    // The plant went on with the drive's clock: every ms since the last SYNC was stepped, and the motor
    // current followed the ramp to zero.
    let node = bus.node();
    assert!(node.stats().plant_steps - steps_before >= 199);
    assert!(node.stats().unsynced_steps >= 199);
    assert!(node.plant().state().current_a.abs() < 1e-3 * plant_before);
    // The statusword says so over SDO (no SYNC needed), and in the TPDO once SYNCs come back.
    let word = read(&mut bus, 0x6041, 0).unwrap() as u16;
    assert_eq!(
        Cia402State::from_statusword(word),
        Some(Cia402State::SwitchOnDisabled)
    );
    assert_eq!(
        read(&mut bus, 0x6077, 0),
        Ok(0),
        "torque actual, measured without SYNC"
    );
    let ev = cycle(&mut bus, None);
    assert_eq!(state_of(&ev), Cia402State::SwitchOnDisabled);
    assert_eq!(tpdo(&ev).unwrap().torque_actual, 0);
    assert!(bus.node().master_lost());
    // The master's heartbeat returning clears the communication error: EMCY "error reset".
    master_heartbeat(&mut bus);
    let e = emcys(&drain(&mut bus));
    assert_eq!(e.len(), 1);
    assert!(e[0].is_reset() && e[0].register == 0);
    assert!(!bus.node().master_lost());
}

#[test]
fn quick_stop_option_6_ramps_and_stays_in_quick_stop_active() {
    let mut bus = bus_with(FaultsConfig::default());
    supervise(&mut bus, 20, 3, 6, 0, 100_000);
    enable(&mut bus);
    let last_hb = run_supervised(&mut bus, 100, -800);
    let trace = silence(&mut bus, 100);
    let deadline = last_hb + 20 * MS;
    assert_eq!(emcy_times(&trace)[0].0, deadline);
    // -800 ‰ at 100 000 ‰/s: zero after 8 ms, and quick stop active stays.
    let zero = trace
        .iter()
        .find(|m| m.t_ns > deadline && m.current_a == 0.0)
        .unwrap();
    assert!((deadline + 7 * MS..=deadline + 9 * MS).contains(&zero.t_ns));
    assert!(
        trace
            .iter()
            .filter(|m| m.t_ns < zero.t_ns && m.t_ns >= deadline)
            .all(|m| m.current_a < 0.0)
    );
    assert_eq!(trace.last().unwrap().state, Cia402State::QuickStopActive);
    assert_eq!(bus.node().ramp_permille(), Some(0.0));
}

#[test]
fn disable_voltage_on_master_loss_takes_torque_off_at_once() {
    let mut bus = bus_with(FaultsConfig::default());
    supervise(&mut bus, 50, 2, 2, 0, 20_000);
    enable(&mut bus);
    let last_hb = run_supervised(&mut bus, 100, 1500);
    let trace = silence(&mut bus, 100);
    let deadline = last_hb + 50 * MS;
    let at = trace.iter().find(|m| m.t_ns == deadline).unwrap();
    assert_eq!(at.state, Cia402State::SwitchOnDisabled);
    assert_eq!(at.current_a, 0.0);
    assert_eq!(emcy_times(&trace), vec![(deadline, 0x8130, 0x11)]);
}

#[test]
fn fault_on_master_loss_ramps_by_0x605e_and_resets_only_once_the_master_is_back() {
    let mut bus = bus_with(FaultsConfig::default());
    // Fault (1); fault reaction 2: ramp at 50 000 ‰/s, then fault.
    supervise(&mut bus, 30, 1, 2, 2, 50_000);
    enable(&mut bus);
    let last_hb = run_supervised(&mut bus, 100, 1000);
    let trace = silence(&mut bus, 60);
    let deadline = last_hb + 30 * MS;
    assert_eq!(
        first_time(&trace, Cia402State::FaultReactionActive),
        Some(deadline)
    );
    let fault = first_time(&trace, Cia402State::Fault).unwrap();
    assert!((deadline + 19 * MS..=deadline + 21 * MS).contains(&fault));
    let reaction: Vec<f64> = trace
        .iter()
        .filter(|m| m.state == Cia402State::FaultReactionActive)
        .map(|m| m.current_a)
        .collect();
    assert!(reaction.len() >= 19 && reaction[0] > 0.0);
    assert!(reaction.windows(2).all(|w| w[1] < w[0]));
    assert_eq!(read(&mut bus, 0x603F, 0), Ok(0x8130));
    assert_eq!(read(&mut bus, 0x1001, 0), Ok(0x11));
    // A fault reset while the master is still silent does nothing.
    let reset = |bus: &mut SimBus| {
        for cw in [0x00, Command::FaultReset.controlword()] {
            bus.send(
                &Rpdo1 {
                    controlword: cw,
                    target_torque: 0,
                }
                .encode(node()),
            )
            .unwrap();
        }
        drain(bus)
    };
    reset(&mut bus);
    assert_eq!(bus.node().power_state(), Cia402State::Fault);
    master_heartbeat(&mut bus);
    let e = emcys(&drain(&mut bus));
    assert_eq!((e.len(), e[0].code, e[0].register), (1, 0, 0x01));
    let e = emcys(&reset(&mut bus));
    assert!(e.len() == 1 && e[0].is_reset() && e[0].register == 0);
    assert_eq!(bus.node().power_state(), Cia402State::SwitchOnDisabled);
    assert_eq!(read(&mut bus, 0x603F, 0), Ok(0));
}

#[test]
fn monitoring_starts_at_the_first_heartbeat_and_a_clean_stop_trips_nothing() {
    let mut bus = bus_with(FaultsConfig::default());
    supervise(&mut bus, 50, 3, 2, 0, 20_000);
    enable(&mut bus);
    // Configured, but the master never sent a heartbeat: a real consumer does not monitor yet.
    for _ in 0..300 {
        assert!(emcys(&cycle(&mut bus, Some(run(200)))).is_empty());
    }
    assert!(emcy_times(&silence(&mut bus, 300)).is_empty());
    assert_eq!(bus.node().power_state(), Cia402State::OperationEnabled);
    // The clean stop sead does: disable, switch the consumer off, then stop the heartbeat.
    let last = run_supervised(&mut bus, 100, 200);
    let ev = cycle(
        &mut bus,
        Some(Rpdo1 {
            controlword: Command::Shutdown.controlword(),
            target_torque: 0,
        }),
    );
    assert_eq!(state_of(&ev), Cia402State::ReadyToSwitchOn);
    assert!(bus.now_ns() - last < 50 * MS);
    write(&mut bus, 0x1016, 1, &0u32.to_le_bytes()).unwrap();
    let trace = silence(&mut bus, 1000);
    assert!(emcy_times(&trace).is_empty());
    assert_eq!(bus.node().stats().consumer_timeouts, 0);
    assert_eq!(bus.node().power_state(), Cia402State::ReadyToSwitchOn);
    // Heartbeats of another node are not the master's.
    supervise(&mut bus, 50, 3, 2, 0, 20_000);
    master_heartbeat(&mut bus);
    let mut codes = Vec::new();
    for _ in 0..100 {
        bus.send(&sead::io::can::CanFrame::new(0x77E, &[5]).unwrap())
            .unwrap();
        bus.advance(Duration::from_millis(1));
        codes.extend(emcys(&drain(&mut bus)).iter().map(|e| e.code));
    }
    assert_eq!(codes, vec![0x8130]);
}

#[test]
fn supervision_objects_check_access_and_range() {
    let mut bus = bus_with(FaultsConfig::default());
    // Defaults: consumer off, fault on connection loss (CiA 402's default), option codes, limits, slope.
    assert_eq!(read(&mut bus, 0x1016, 0), Ok(1));
    assert_eq!(read(&mut bus, 0x1016, 1), Ok(0));
    assert_eq!(read(&mut bus, 0x6007, 0), Ok(1));
    assert_eq!(read(&mut bus, 0x605A, 0), Ok(5));
    assert_eq!(read(&mut bus, 0x605E, 0), Ok(0));
    assert_eq!(read(&mut bus, 0x6072, 0), Ok(2760));
    assert_eq!(read(&mut bus, 0x6073, 0), Ok(2760));
    assert_eq!(read(&mut bus, 0x6087, 0), Ok(20_000));
    assert_eq!(read(&mut bus, 0x1016, 2), Err(SdoAbort::NoSuchSubIndex));
    assert_eq!(write(&mut bus, 0x1016, 0, &[2]), Err(SdoAbort::ReadOnly));
    let entry = |v: u32| v.to_le_bytes();
    assert_eq!(
        write(&mut bus, 0x1016, 1, &entry(0x0100_0032 | 0x7F << 16)),
        Err(SdoAbort::InvalidValue),
        "reserved bits"
    );
    assert_eq!(
        write(&mut bus, 0x1016, 1, &entry(0x0000_0032)),
        Err(SdoAbort::InvalidValue),
        "node id 0 with a time"
    );
    assert_eq!(
        write(&mut bus, 0x1016, 1, &entry(0x0080_0032)),
        Err(SdoAbort::InvalidValue),
        "node id 128"
    );
    assert_eq!(
        write(&mut bus, 0x1016, 1, &[0x32, 0, 0x7F]),
        Err(SdoAbort::LengthMismatch)
    );
    let i16b = |v: i16| v.to_le_bytes();
    assert_eq!(
        write(&mut bus, 0x6007, 0, &i16b(-1)),
        Err(SdoAbort::ValueTooLow)
    );
    assert_eq!(
        write(&mut bus, 0x6007, 0, &i16b(4)),
        Err(SdoAbort::ValueTooHigh)
    );
    assert_eq!(
        write(&mut bus, 0x6007, 0, &[3]),
        Err(SdoAbort::LengthMismatch)
    );
    assert_eq!(
        write(&mut bus, 0x605A, 0, &i16b(3)),
        Err(SdoAbort::InvalidValue)
    );
    assert_eq!(
        write(&mut bus, 0x605A, 0, &i16b(9)),
        Err(SdoAbort::ValueTooHigh)
    );
    assert_eq!(
        write(&mut bus, 0x605A, 0, &i16b(-2)),
        Err(SdoAbort::ValueTooLow)
    );
    assert_eq!(
        write(&mut bus, 0x605E, 0, &i16b(3)),
        Err(SdoAbort::InvalidValue)
    );
    assert_eq!(
        write(&mut bus, 0x605E, 0, &i16b(5)),
        Err(SdoAbort::ValueTooHigh)
    );
    assert_eq!(
        write(&mut bus, 0x6073, 0, &[0, 0]),
        Err(SdoAbort::ValueTooLow)
    );

    assert_eq!(
        write(&mut bus, 0x6087, 0, &[0; 4]),
        Err(SdoAbort::ValueTooLow)
    );
    assert_eq!(
        write(&mut bus, 0x6087, 0, &[1, 0]),
        Err(SdoAbort::LengthMismatch)
    );
    // Nothing of the refused writes stuck.
    assert_eq!(read(&mut bus, 0x1016, 1), Ok(0));
    assert_eq!(read(&mut bus, 0x6007, 0), Ok(1));
    assert_eq!(read(&mut bus, 0x605A, 0), Ok(5));
    // Every supported code is accepted, also once operational.
    nmt(&mut bus, NmtCommand::Start);
    for v in [0i16, 1, 2, 3] {
        write(&mut bus, 0x6007, 0, &i16b(v)).unwrap();
    }
    for v in [0i16, 1, 2, 5, 6] {
        write(&mut bus, 0x605A, 0, &i16b(v)).unwrap();
    }
    for v in [0i16, 1, 2] {
        write(&mut bus, 0x605E, 0, &i16b(v)).unwrap();
    }
    write(&mut bus, 0x1016, 1, &entry(0x007F_0032)).unwrap();
    write(&mut bus, 0x6073, 0, &500u16.to_le_bytes()).unwrap();
    assert_eq!(read(&mut bus, 0x1016, 1), Ok(0x007F_0032));
    assert_eq!(read(&mut bus, 0x6073, 0), Ok(500));
}

#[test]
fn the_drives_own_limits_clamp_whatever_the_master_sends() {
    let p = SimParams::default();
    let k_m = p.sea.torque_constant_nm_per_a;
    let rated_current_a = (p.rated_torque_nm / k_m * 1e3).round() / 1e3;
    let mut bus = bus_with(FaultsConfig::default());
    // 0x6073 = 200 ‰ of the rated current.
    write(&mut bus, 0x6073, 0, &200u16.to_le_bytes()).unwrap();
    enable(&mut bus);
    let ev = cycle(&mut bus, Some(run(1000)));
    let i = bus.node().current_command_a();
    assert!((i - 0.2 * rated_current_a).abs() < 1e-9, "current {i} A");
    assert_ne!(tpdo(&ev).unwrap().statusword & sw::INTERNAL_LIMIT_ACTIVE, 0);
    cycle(&mut bus, Some(run(-3000)));
    assert!((bus.node().current_command_a() + 0.2 * rated_current_a).abs() < 1e-9);
    // The torque limit 0x6072 is the tighter one now: 100 ‰ of rated torque.
    write(&mut bus, 0x6072, 0, &100u16.to_le_bytes()).unwrap();
    cycle(&mut bus, Some(run(1000)));
    let i = bus.node().current_command_a();
    assert!(
        (i - 0.1 * p.rated_torque_nm / k_m).abs() < 1e-9,
        "current {i} A"
    );
    // A quick stop ramps from what the drive applied (the clamped torque), not from the target.
    write(&mut bus, 0x6072, 0, &500u16.to_le_bytes()).unwrap();
    write(&mut bus, 0x6073, 0, &3000u16.to_le_bytes()).unwrap();
    cycle(&mut bus, Some(run(2000)));
    let ev = cycle(
        &mut bus,
        Some(Rpdo1 {
            controlword: Command::QuickStop.controlword(),
            target_torque: 2000,
        }),
    );
    assert_eq!(state_of(&ev), Cia402State::QuickStopActive);
    let r = bus.node().ramp_permille().unwrap();
    assert!((479.0..500.0).contains(&r), "ramp at {r} ‰");
    // Limits above the power stage's (2760 ‰ = 5 A here) are accepted, and the power stage still caps.
    write(&mut bus, 0x6072, 0, &10_000u16.to_le_bytes()).unwrap();
    write(&mut bus, 0x6073, 0, &10_000u16.to_le_bytes()).unwrap();
    enable(&mut bus);
    cycle(&mut bus, Some(run(i16::MAX)));
    assert_eq!(bus.node().current_command_a(), p.sea.drive.current_limit_a);
}

fn assert_defaults(bus: &mut SimBus) {
    assert_eq!(read(bus, 0x1016, 1), Ok(0));
    assert_eq!(read(bus, 0x1017, 0), Ok(100));
    assert_eq!(read(bus, 0x6007, 0), Ok(1));
    assert_eq!(read(bus, 0x605A, 0), Ok(5));
    assert_eq!(read(bus, 0x605E, 0), Ok(0));
    assert_eq!(read(bus, 0x6060, 0), Ok(0));
    assert_eq!(read(bus, 0x6061, 0), Ok(0));
    assert_eq!(read(bus, 0x6072, 0), Ok(2760));
    assert_eq!(read(bus, 0x6073, 0), Ok(2760));
    assert_eq!(read(bus, 0x6087, 0), Ok(20_000));
    assert_eq!(read(bus, 0x1A00, 0), Ok(3));
    assert_eq!(read(bus, 0x1800, 1), Ok(0x181));
    assert_eq!(read(bus, 0x1400, 2), Ok(255));
}

/// Configuration that differs from every default the reboot must restore.
fn configure_everything(bus: &mut SimBus) {
    supervise(bus, 50, 3, 6, 2, 30_000);
    write(bus, 0x1017, 0, &20u16.to_le_bytes()).unwrap();
    write(bus, 0x6072, 0, &1500u16.to_le_bytes()).unwrap();
    write(bus, 0x6073, 0, &1500u16.to_le_bytes()).unwrap();
    write(bus, 0x1400, 2, &[254]).unwrap();
}

#[test]
fn drive_reboot_boots_up_with_defaults_and_the_sensor_board_goes_on() {
    let mut bus = bus_with(FaultsConfig {
        drive_reboot: Some(RebootConfig {
            at_s: 0.2,
            down_s: 0.02,
        }),
        ..FaultsConfig::default()
    });
    configure_everything(&mut bus);
    enable(&mut bus);
    let position = |bus: &mut SimBus| read(bus, 0x6064, 0).unwrap() as i32;
    let mut positions = Vec::new();
    let mut per_sync = Vec::new();
    for k in 0..300 {
        if k % 10 == 0 {
            master_heartbeat(&mut bus);
        }
        let ev = cycle(&mut bus, Some(run(1500)));
        let s = bus.node().stats().syncs;
        if s == 199 || s == 221 {
            positions.push(position(&mut bus));
        }
        per_sync.push((s, ev));
    }
    // The drive counts its position from where the motor stood when it booted.
    assert!(
        positions[0].abs() > 20,
        "the motor has moved: {positions:?}"
    );
    assert!(
        positions[1].abs() < positions[0].abs() / 10,
        "{positions:?}"
    );
    // From 200 ms on: power lost (no torque, nothing from the drive) for 20 ms, then one boot-up message.
    let drive_ids = [0x081, 0x181, 0x581, 0x701];
    for (sync, ev) in &per_sync {
        let drive = drive_ids
            .iter()
            .map(|&id| frames_with_id(ev, id).len())
            .sum::<usize>();
        assert_eq!(
            frames_with_id(ev, 0x120).len(),
            1,
            "the sensor board goes on"
        );
        if (200..220).contains(sync) {
            assert_eq!(drive, 0, "SYNC {sync}: {ev:?}");
        }
    }
    let boots: Vec<u64> = per_sync
        .iter()
        .filter(|(_, ev)| frames_with_id(ev, 0x701).iter().any(|f| f.data() == [0]))
        .map(|(s, _)| *s)
        .collect();
    assert_eq!(boots, vec![220]);
    assert_eq!(bus.node().nmt_state(), NmtState::PreOperational);
    assert_eq!(bus.node().power_state(), Cia402State::SwitchOnDisabled);
    assert_eq!(bus.node().current_command_a(), 0.0);
    assert_defaults(&mut bus);
    // The consumer heartbeat is off after the reboot: silence trips nothing.
    assert!(emcy_times(&silence(&mut bus, 200)).is_empty());
}

#[test]
fn nmt_resets_restore_what_a_real_drive_restores() {
    let mut bus = bus_with(FaultsConfig::default());
    configure_everything(&mut bus);
    enable(&mut bus);
    master_heartbeat(&mut bus);
    // Reset communication: boot-up, communication objects (0x1016, 0x1017, PDOs) back to default; the
    // application objects and the 402 state stay.
    nmt(&mut bus, NmtCommand::ResetCommunication);
    assert_eq!(frames_with_id(&drain(&mut bus), 0x701)[0].data(), &[0]);
    assert_eq!(bus.node().nmt_state(), NmtState::PreOperational);
    assert_eq!(read(&mut bus, 0x1016, 1), Ok(0));
    assert_eq!(read(&mut bus, 0x1017, 0), Ok(100));
    assert_eq!(read(&mut bus, 0x1400, 2), Ok(255));
    assert_eq!(read(&mut bus, 0x6007, 0), Ok(3));
    assert_eq!(read(&mut bus, 0x6060, 0), Ok(10));
    assert_eq!(bus.node().power_state(), Cia402State::OperationEnabled);
    // Its consumer heartbeat is off: the master's silence trips nothing.
    assert!(emcy_times(&silence(&mut bus, 200)).is_empty());
    // Reset node: everything back to default, 402 state machine restarted.
    configure_everything(&mut bus);
    master_heartbeat(&mut bus);
    nmt(&mut bus, NmtCommand::ResetNode);
    assert_eq!(frames_with_id(&drain(&mut bus), 0x701)[0].data(), &[0]);
    assert_eq!(bus.node().power_state(), Cia402State::SwitchOnDisabled);
    assert_defaults(&mut bus);
    assert!(emcy_times(&silence(&mut bus, 200)).is_empty());
}

#[test]
fn sto_clears_voltage_enabled_drops_torque_and_refuses_operation() {
    let mut bus = bus_with(FaultsConfig {
        sto: window(0.1, Some(0.2)),
        ..FaultsConfig::default()
    });
    enable(&mut bus);
    let mut seen = Vec::new();
    for _ in 0..96 {
        let ev = cycle(&mut bus, Some(run(1000)));
        seen.push(tpdo(&ev).unwrap().statusword);
    }
    assert_eq!(
        Cia402State::from_statusword(seen[95]),
        Some(Cia402State::OperationEnabled)
    );
    assert_ne!(seen[95] & sw::VOLTAGE_ENABLED, 0);
    // SYNC 100: STO. Torque off in the same period, switch on disabled.
    let ev = cycle(&mut bus, Some(run(1000)));
    assert_eq!(bus.node().stats().syncs, 100);
    let word = tpdo(&ev).unwrap().statusword;
    assert_eq!(
        Cia402State::from_statusword(word),
        Some(Cia402State::SwitchOnDisabled)
    );
    assert_eq!(word & sw::VOLTAGE_ENABLED, 0);
    assert_eq!(bus.node().current_command_a(), 0.0);
    // The master tries to enable: ready to switch on and switched on show no voltage; operation refused.
    let mut words = Vec::new();
    for cmd in [
        Command::Shutdown,
        Command::SwitchOn,
        Command::EnableOperation,
        Command::EnableOperation,
    ] {
        let r = Rpdo1 {
            controlword: cmd.controlword(),
            target_torque: 500,
        };
        words.push(tpdo(&cycle(&mut bus, Some(r))).unwrap().statusword);
    }
    let states: Vec<_> = words
        .iter()
        .map(|w| Cia402State::from_statusword(*w).unwrap())
        .collect();
    assert_eq!(
        states,
        vec![
            Cia402State::ReadyToSwitchOn,
            Cia402State::SwitchedOn,
            Cia402State::SwitchedOn,
            Cia402State::SwitchedOn
        ]
    );
    assert!(words.iter().all(|w| w & sw::VOLTAGE_ENABLED == 0));
    assert_eq!(bus.node().current_command_a(), 0.0);
    // STO released at 200 ms: voltage back, enable works.
    while bus.node().stats().syncs < 200 {
        cycle(&mut bus, Some(run(0)));
    }
    let ev = cycle(&mut bus, Some(run(0)));
    assert_ne!(tpdo(&ev).unwrap().statusword & sw::VOLTAGE_ENABLED, 0);
    assert_eq!(
        state_of(&cycle(&mut bus, Some(run(300)))),
        Cia402State::OperationEnabled
    );
}

#[test]
fn quick_stop_input_ramps_to_zero_and_holds_off_operation_while_active() {
    let mut bus = bus_with(FaultsConfig {
        quick_stop: window(0.1, Some(0.2)),
        ..FaultsConfig::default()
    });
    // Default 0x605A = 5: ramp at 0x6087, stay in quick stop active.
    enable(&mut bus);
    while bus.node().stats().syncs < 99 {
        cycle(&mut bus, Some(run(1000)));
    }
    let before = bus.node().current_command_a();
    let mut currents = Vec::new();
    let mut states = Vec::new();
    for _ in 0..80 {
        let ev = cycle(&mut bus, Some(run(1000)));
        states.push(state_of(&ev));
        currents.push(bus.node().current_command_a());
    }
    // The drive leaves operation enabled by itself at SYNC 100, ramps 1000 ‰ at 20 000 ‰/s (50 ms) and
    // stays in quick stop active; the master's "enable operation" each cycle is refused meanwhile.
    assert!(states.iter().all(|s| *s == Cia402State::QuickStopActive));
    assert!(currents[0] < before && currents[0] > 0.9 * before);
    assert!(currents.windows(2).all(|w| w[1] <= w[0]));
    let zero = currents.iter().position(|&i| i == 0.0).unwrap();
    assert!((48..=51).contains(&zero), "zero after {zero} ms");
    // Released at 200 ms: "enable operation" from quick stop active (transition 16) works again.
    while bus.node().stats().syncs < 200 {
        cycle(&mut bus, Some(run(1000)));
    }
    assert_eq!(
        state_of(&cycle(&mut bus, Some(run(1000)))),
        Cia402State::OperationEnabled
    );
}

#[test]
fn sensor_board_reboot_restarts_its_encoder_count_and_counter() {
    let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
    let mut bus = bus_with(FaultsConfig {
        sensor_reboot: Some(RebootConfig {
            at_s: 0.3,
            down_s: 0.005,
        }),
        ..FaultsConfig::default()
    });
    enable(&mut bus);
    let mut board = Vec::new();
    let mut drive_position = Vec::new();
    for _ in 0..400 {
        let ev = cycle(&mut bus, Some(run(1500)));
        let s = bus.node().stats().syncs;
        for f in frames_with_id(&ev, 0x120) {
            let raw = layout.decode_raw(f.data()).unwrap();
            board.push((s, raw.counter, raw.encoder_counts));
        }
        drive_position.push((s, tpdo(&ev).unwrap().position_actual));
    }
    // SYNCs 300..=304 bring no sensor frame; SYNC 305 counter 0, encoder from 0.
    let syncs: Vec<u64> = board.iter().map(|b| b.0).collect();
    assert!((300..305).all(|s| !syncs.contains(&s)));
    let before = board.iter().find(|b| b.0 == 299).unwrap();
    let after = board.iter().find(|b| b.0 == 305).unwrap();
    assert!(before.2.abs() > 20, "the motor has moved: {before:?}");
    assert_eq!((after.1, after.2), (0, 0));
    let next = board.iter().find(|b| b.0 == 306).unwrap();
    assert_eq!(next.1, 1);
    // The drive's own position goes on from the same encoder: equal to the board's count before, offset by
    // the count at the board's power-up after.
    let p = |s| drive_position.iter().find(|d| d.0 == s).unwrap().1;
    for &(s, _, enc) in &board {
        let offset = if s < 300 { 0 } else { p(305) };
        assert_eq!(p(s) - enc, offset, "SYNC {s}");
    }
    assert!(p(305) > p(299), "the drive's count keeps increasing");
}

#[test]
fn tpdo1_stop_keeps_heartbeat_and_sdo() {
    let mut bus = bus_with(FaultsConfig {
        tpdo_stop: window(0.1, Some(0.3)),
        ..FaultsConfig::default()
    });
    enable(&mut bus);
    let mut tpdos = Vec::new();
    let mut beats = Vec::new();
    for _ in 0..400 {
        let ev = cycle(&mut bus, Some(run(100)));
        let s = bus.node().stats().syncs;
        if tpdo(&ev).is_some() {
            tpdos.push(s);
        }
        if !frames_with_id(&ev, 0x701).is_empty() {
            beats.push(s);
        }
        if s == 200 {
            let word = read(&mut bus, 0x6041, 0).unwrap() as u16;
            assert_eq!(
                Cia402State::from_statusword(word),
                Some(Cia402State::OperationEnabled)
            );
        }
    }
    assert!(tpdos.iter().all(|s| !(100..300).contains(s)));
    assert_eq!(tpdos.len(), 400 - 200);
    assert_eq!(beats, vec![100, 200, 300, 400]);
    assert_eq!(bus.node().stats().tpdo_suppressed, 200);
}

#[test]
fn bus_off_silences_the_drive_which_reacts_by_0x6007_and_reports_recovery() {
    let mut bus = bus_with(FaultsConfig {
        bus_off: window(0.1, Some(0.15)),
        ..FaultsConfig::default()
    });
    write(&mut bus, 0x6007, 0, &2i16.to_le_bytes()).unwrap();
    enable(&mut bus);
    let mut log = Vec::new();
    for _ in 0..200 {
        let ev = cycle(&mut bus, Some(run(800)));
        let s = bus.node().stats().syncs;
        if s == 120 {
            // Off the bus: an SDO request goes unanswered.
            assert!(
                try_sdo(
                    &mut bus,
                    sead::io::canopen::sdo::SdoRequest::InitiateUpload {
                        addr: sead::io::canopen::sdo::ObjAddr::new(0x6041, 0)
                    }
                )
                .is_none()
            );
            assert_eq!(bus.node().power_state(), Cia402State::SwitchOnDisabled);
            assert_eq!(bus.node().current_command_a(), 0.0);
        }
        log.push((s, ev));
    }
    for (s, ev) in &log {
        assert_eq!(
            frames_with_id(ev, 0x120).len(),
            1,
            "the sensor board is not bus-off"
        );
        let silent = [0x081, 0x181, 0x581, 0x701]
            .iter()
            .all(|&id| frames_with_id(ev, id).is_empty());
        if (100..150).contains(s) {
            assert!(silent, "SYNC {s}: {ev:?}");
        }
    }
    let recovered: Vec<_> = log
        .iter()
        .flat_map(|(s, ev)| emcys(ev).into_iter().map(move |e| (*s, e.code)))
        .collect();
    assert_eq!(recovered, vec![(150, 0x8140)]);
    let (_, ev) = log.iter().find(|(s, _)| *s == 151).unwrap();
    assert_eq!(state_of(ev), Cia402State::SwitchOnDisabled);
}

#[test]
fn the_sensor_frame_goes_out_on_the_configured_id() {
    let mut bus = SimBus::new(&SimParams {
        sensor_frame_id: 0x130,
        ..SimParams::default()
    })
    .unwrap();
    let ev = cycle(&mut bus, None);
    assert_eq!(frames_with_id(&ev, 0x130).len(), 1);
    assert!(frames_with_id(&ev, 0x120).is_empty());
    for bad in [
        0x000, 0x080, 0x181, 0x201, 0x581, 0x601, 0x701, 0x081, 0x800,
    ] {
        assert!(
            SimBus::new(&SimParams {
                sensor_frame_id: bad,
                ..SimParams::default()
            })
            .is_err(),
            "{bad:#x}"
        );
    }
}

#[test]
fn lockstep_plant_waits_for_sync_while_the_master_is_alive() {
    let mut bus = bus_with(FaultsConfig::default());
    supervise(&mut bus, 50, 3, 2, 0, 20_000);
    enable(&mut bus);
    run_supervised(&mut bus, 50, 500);
    let steps = bus.node().stats().plant_steps;
    // The master keeps its heartbeat but sends no SYNC for 300 ms: no timeout, and the plant waits.
    for k in 0..300 {
        if k % 10 == 0 {
            master_heartbeat(&mut bus);
        }
        bus.advance(Duration::from_millis(1));
        assert!(emcys(&drain(&mut bus)).is_empty());
    }
    assert_eq!(bus.node().stats().plant_steps, steps);
    assert_eq!(bus.node().power_state(), Cia402State::OperationEnabled);
    assert_eq!(
        state_of(&cycle(&mut bus, Some(run(500)))),
        Cia402State::OperationEnabled
    );
    assert_eq!(bus.node().stats().plant_steps, steps + 1);
}

#[test]
fn a_runner_that_polls_late_gets_the_reaction_at_its_exact_times() {
    use sead::sim::consumer::ConsumerState;
    let mut bus = bus_with(FaultsConfig::default());
    supervise(&mut bus, 50, 3, 2, 0, 20_000);
    enable(&mut bus);
    let last_hb = run_supervised(&mut bus, 100, 1000);
    // One poll 300 ms later (a stalled runner): the deadline, the ramp and the plant are all caught up on
    // the node's clock grid.
    bus.advance(Duration::from_millis(300));
    let deadline = last_hb + 50 * MS;
    let node = bus.node();
    assert_eq!(node.consumer(), ConsumerState::TimedOut { at_ns: deadline });
    assert_eq!(node.power_state(), Cia402State::SwitchOnDisabled);
    let since = node.state_since_ns();
    assert!(
        (deadline + 48 * MS..=deadline + 51 * MS).contains(&since),
        "{} ms after the deadline",
        (since - deadline) as f64 / 1e6
    );
    assert!(node.stats().unsynced_steps >= 299);
    assert!(node.plant().state().current_a.abs() < 1e-3);
    assert_eq!(emcys(&drain(&mut bus)).len(), 1);
}

#[test]
fn free_running_drive_reacts_on_the_same_clock_as_its_plant() {
    use sead::io::can::CanFrame;
    use sead::io::canopen::sdo::{Expedited, Initiate, ObjAddr, SdoRequest};
    use sead::sim::{SimNode, Timing};
    let mut n = SimNode::new(&SimParams {
        timing: Timing::FreeRun,
        ..SimParams::default()
    })
    .unwrap();
    let mut t = 0u64;
    let send = |n: &mut SimNode, f: CanFrame, t: u64| {
        n.handle(&f, t);
        while n.pop().is_some() {}
    };
    let download = |index: u16, sub: u8, data: &[u8]| {
        SdoRequest::InitiateDownload {
            addr: ObjAddr::new(index, sub),
            init: Initiate::Expedited(Expedited::new(data).unwrap()),
        }
        .to_frame(node())
    };
    send(
        &mut n,
        download(0x1016, 1, &0x007F_0014u32.to_le_bytes()),
        t,
    );
    send(&mut n, download(0x6007, 0, &3i16.to_le_bytes()), t);
    send(&mut n, download(0x605A, 0, &1i16.to_le_bytes()), t);
    send(&mut n, download(0x6060, 0, &[10]), t);
    send(&mut n, CanFrame::new(0x000, &[1, 1]).unwrap(), t);
    let hb = CanFrame::new(0x77F, &[5]).unwrap();
    for (k, cw) in [0x06u16, 0x07, 0x0F].into_iter().enumerate() {
        t = (k as u64 + 1) * MS;
        let r = Rpdo1 {
            controlword: cw,
            target_torque: 600,
        };
        send(&mut n, r.encode(node()), t);
    }
    let mut last_hb = 0;
    for k in 0..200u64 {
        t = 4 * MS + k * MS;
        if k % 10 == 0 {
            send(&mut n, hb, t);
            last_hb = t;
        }
        n.poll(t);
        while n.pop().is_some() {}
    }
    assert_eq!(n.power_state(), Cia402State::OperationEnabled);
    let steps = n.stats().plant_steps;
    // Silence, polled every 0.5 ms: the deadline at its exact time, then 600 ‰ at 20 000 ‰/s = 30 ms.
    let deadline = last_hb + 20 * MS;
    let mut left_at = None;
    while t < deadline + 60 * MS {
        t += MS / 2;
        n.poll(t);
        while n.pop().is_some() {}
        if left_at.is_none() && n.power_state() != Cia402State::OperationEnabled {
            left_at = Some(t);
        }
    }
    assert_eq!(left_at, Some(deadline));
    assert_eq!(n.power_state(), Cia402State::SwitchOnDisabled);
    let off = n.state_since_ns() - deadline;
    assert!((29 * MS..=31 * MS).contains(&off), "{off} ns");
    assert_eq!(
        n.stats().unsynced_steps,
        0,
        "free-run: the plant was on this clock anyway"
    );
    assert!(n.stats().plant_steps - steps >= 70);
}
