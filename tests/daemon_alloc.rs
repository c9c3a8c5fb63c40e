//! The 1 kHz path allocates nothing after start-up: a counting global allocator (this test binary's own)
//! watches thousands of cycles of the real cycle and the real loop, per `ActuatorIo` implementation: CANopen
//! over the in-process simulated SEA and over a replayed recording of it; and six axes in one loop
//! (`config/exo-sim.toml`) through a `setpoints` command, a sensor fault on one axis stopping all six,
//! the group reset and enable; and four axes on two buses (`config/exo-2bus.toml`) likewise. The frame
//! tap is on throughout, as during an MCAP recording (frames kept, and dropped once its queue is full).

use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use sead::io::actuator::ActuatorIo;
use sead::io::can::Bus;
use sead::os;
use sead::rt::channels::{Applied, Channels};
use sead::rt::command::{Command, Target};
use sead::rt::cycle::ControlCycle;
use sead::rt::lease::LeaseState;
use sead::rt::runner::{self, RunFor, RunReport};
use sead::service::app;
use sead::service::config::{GainKeys, Settings};
use sead::service::simulated::sim_params_all;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;
use sead_test_support::alloc;
use sead_test_support::inproc::{self, Recording, Replay, tapped};

#[global_allocator]
static GLOBAL: alloc::Counting = alloc::Counting;

fn settings() -> Settings {
    inproc::sim_settings()
}

fn sim_bus(s: &Settings) -> SimBus {
    inproc::sim_bus(s, FaultsConfig::default())
}

fn cycle<A: ActuatorIo>(io: A) -> (ControlCycle<A>, Channels) {
    let ch = Channels::new(256);
    let io = tapped(io, &ch);
    (ControlCycle::new(io, &settings()).expect("cycle"), ch)
}

/// The real loop (sleep on the absolute grid, histograms, telemetry, safe stop) for 1500 cycles of `c`,
/// every allocation of the process counted from its warm-up mark on: its report and that count.
fn run_counted<A: ActuatorIo>(c: &mut ControlCycle<A>, ch: &Channels) -> (RunReport, u64) {
    let mut counted_from = u64::MAX;
    let mut start_counting = || counted_from = alloc::total();
    let report = runner::run(
        c,
        ch,
        Duration::from_millis(1),
        RunFor::Cycles(1500),
        &mut start_counting,
    );
    (report, alloc::total().saturating_sub(counted_from))
}

/// `cycles` cycles of the simulated SEA as received, recorded before anything is counted.
fn recorded(cycles: u64) -> Replay {
    let s = settings();
    let bus = Recording::new(sim_bus(&s), cycles as usize);
    let (mut c, ch) = cycle(app::can_actuators(bus, &s, os::now_ns).expect("actuators"));
    for k in 0..cycles {
        c.step(k * 1_000_000, false, &ch);
        while ch.telemetry.pop().is_some() {}
    }
    Replay::new(std::sync::Arc::new(c.into_io().into_bus().cycles))
}

/// 10 000 stepped cycles after a warm-up of 1000, a command crossing the queue half-way.
fn stepped_cycles_allocate_nothing<A: ActuatorIo>(io: A, what: &str) {
    let (mut c, ch) = cycle(io);
    for k in 0..1000 {
        c.step(k * 1_000_000, false, &ch);
        while ch.telemetry.pop().is_some() {}
    }
    let counted_from = alloc::total();
    for k in 1000..11_000 {
        let send = |id, client, command| {
            ch.queue(id, client, 0, command).expect("queue");
        };
        if k == 5000 {
            // Commands cross the queue and are applied without allocating either: a lease, a setpoint
            // and a retune from its holder, a refused one from another client.
            send(1, 7, Command::Lease { ms: Some(50) });
            send(2, 7, Command::Track(Target::Setpoint(15.0)));
            send(
                3,
                7,
                Command::Retune(GainKeys {
                    wc: Some(12.0),
                    ..GainKeys::default()
                }),
            );
            send(4, 8, Command::Track(Target::Setpoint(-15.0)));
            send(
                5,
                7,
                Command::Retune(GainKeys {
                    wo: Some(1e6),
                    ..GainKeys::default()
                }),
            );
            ch.lease.renew.store(7, Relaxed);
        }
        if k == 5100 {
            // The holder went silent: its lease expires into the fallback (no allocation).
            assert!(matches!(
                ch.lease.snapshot().state,
                LeaseState::Expired { .. }
            ));
        }
        if k == 9000 {
            // The disable line and a lease holder's disconnect.
            send(6, 9, Command::Lease { ms: Some(1000) });
            ch.disable.request();
        }
        if k == 9001 {
            ch.lease.gone.store(9, Relaxed);
        }
        if k == 9100 {
            // The holder's disconnect expired its lease.
            assert!(matches!(
                ch.lease.snapshot().state,
                LeaseState::Expired { holder: 9, .. }
            ));
        }
        if k == 9500 {
            // The expired lease released, then a force tare runs over the next 200 cycles (answered
            // either way: the spring may still be settling).
            send(7, 1, Command::Lease { ms: Some(0) });
            send(8, 1, Command::Tare);
        }
        let s = c.step(k * 1_000_000, false, &ch);
        assert!(s.cmd_nm.is_finite());
        // The telemetry queue fills and drops here: dropping must not allocate either.
    }
    let allocations = alloc::total().saturating_sub(counted_from);
    assert_eq!(allocations, 0, "allocations in 10 000 cycles ({what})");
    assert!(
        ch.frames.dropped() > 0,
        "{what}: nobody drained the frame tap, so it filled and dropped (without allocating)"
    );
    let acks: Vec<_> = std::iter::from_fn(|| ch.acks.pop()).collect();
    let ok: Vec<bool> = acks.iter().take(7).map(|a| a.result.is_ok()).collect();
    assert_eq!(
        ok,
        [true, true, true, false, false, true, true],
        "{what}: {acks:?}"
    );
    assert_eq!(
        acks.get(7).map(|a| a.id),
        Some(8),
        "{what}: the tare answered"
    );
    assert!(
        matches!(acks[2].result, Ok(Applied::Gains(_))),
        "{what}: the retune answers with the applied gains"
    );
    assert_eq!(ch.disable.applied.load(Relaxed), 1, "{what}");
    assert!(
        matches!(ch.lease.snapshot().state, LeaseState::Free),
        "{what}: released"
    );
}

/// A drive reset mid-run (NMT reset node), the fault, the SDO safe-off, `reset` re-running the whole
/// start-up (configuration, supervision, heartbeats) and `enable`: all on the 1 kHz path, none allocating.
fn lifecycle_allocates_nothing(s: &Settings) {
    use sead::io::canopen::NodeId;
    use sead::io::canopen::nmt::{NmtCommand, NmtTarget, encode_nmt};
    use sead::rt::supervisor::State;
    let (mut c, ch) = cycle(app::can_actuators(sim_bus(s), s, os::now_ns).expect("actuators"));
    for k in 0..3000 {
        c.step(k * 1_000_000, false, &ch);
        while ch.telemetry.pop().is_some() {}
    }
    assert_eq!(c.state(), State::Enabled);
    let reset_node = encode_nmt(
        NmtCommand::ResetNode,
        NmtTarget::Node(NodeId::new(1).unwrap()),
    );
    let counted_from = alloc::total();
    c.io_mut().bus_mut().send(&reset_node).expect("send");
    let mut k = 3000;
    let mut run = |c: &mut ControlCycle<_>, n: u64| {
        for _ in 0..n {
            c.step(k * 1_000_000, false, &ch);
            k += 1;
            while ch.telemetry.pop().is_some() {}
        }
    };
    run(&mut c, 100);
    let faulted = c.state();
    ch.queue(1, sead::rt::lease::LOCAL, 0, Command::Reset)
        .expect("queue");
    run(&mut c, 300);
    ch.queue(2, sead::rt::lease::LOCAL, 0, Command::Enable)
        .expect("queue");
    run(&mut c, 500);
    let allocations = alloc::total().saturating_sub(counted_from);
    assert_eq!(
        allocations, 0,
        "allocations through a drive reset, reset and enable"
    );
    assert!(faulted.fault().is_some(), "{faulted:?}");
    assert_eq!(c.state(), State::Enabled);
    assert!(
        c.io()
            .feedback(sead::io::actuator::Axis::FIRST)
            .drive
            .torque_enabled
    );
}

/// Six axes: tracking, one `setpoints` for all, a sensor drop on axis 2 (every axis to zero torque, drives
/// off), the group reset once it is gone and the group enable; then the real loop with six axes.
fn six_axes_allocate_nothing() {
    use sead::io::actuator::MAX_AXES;
    use sead::rt::supervisor::State;
    let exo = Settings::parse(include_str!("../config/exo-sim.toml")).expect("exo-sim.toml");
    let faults: FaultsConfig =
        toml::from_str("[drop_sensor]\nfrom_s = 3.0\nto_s = 3.5\n").expect("faults");
    let bus = SimBus::with_nodes(&sim_params_all(&exo, 1, 2, faults)).expect("sim");
    let ch = Channels::new(256);
    let io = tapped(
        app::can_actuators(bus, &exo, os::now_ns).expect("actuators"),
        &ch,
    );
    let mut c = ControlCycle::new(io, &exo).expect("cycle");
    let mut k = 0;
    let mut frames = 0u64;
    let mut run = |c: &mut ControlCycle<_>, n: u64| {
        for _ in 0..n {
            c.step(k * 1_000_000, false, &ch);
            k += 1;
            while ch.telemetry.pop().is_some() {}
            // The recorder's side of the tap.
            while ch.frames.pop().is_some() {
                frames += 1;
            }
        }
    };
    run(&mut c, 1500);
    let counted_from = alloc::total();
    let mut forces = [None; MAX_AXES];
    forces[..6].copy_from_slice(&[Some(5.0); 6]);
    ch.queue(1, sead::rt::lease::LOCAL, 0, Command::Setpoints(forces))
        .expect("queue");
    run(&mut c, 1600);
    let all_faulted = c.states().all(|s| s.fault().is_some());
    // Past the drop and the sensor's lost-frames window.
    run(&mut c, 1500);
    ch.queue(2, sead::rt::lease::LOCAL, 0, Command::Reset)
        .expect("queue");
    run(&mut c, 300);
    ch.queue(3, sead::rt::lease::LOCAL, 0, Command::Enable)
        .expect("queue");
    run(&mut c, 500);
    let allocations = alloc::total().saturating_sub(counted_from);
    assert_eq!(
        allocations, 0,
        "allocations with six axes through setpoints, a fault, reset and enable"
    );
    // Six drives and boards: at least a SYNC, an RPDO1 and a sensor frame per axis and cycle.
    assert!(frames > 5400 * 6, "{frames} frames tapped in 5400 cycles");
    assert!(all_faulted, "every axis in fault after the drop on one");
    let acks: Vec<_> = std::iter::from_fn(|| ch.acks.pop()).collect();
    let states: Vec<State> = c.states().collect();
    assert!(
        c.states().all(|s| s == State::Enabled),
        "{acks:?} {states:?}"
    );

    let bus =
        SimBus::with_nodes(&sim_params_all(&exo, 1, 0, FaultsConfig::default())).expect("sim");
    let ch = Channels::new(256);
    let io = tapped(
        app::can_actuators(bus, &exo, os::now_ns).expect("actuators"),
        &ch,
    );
    let mut c = ControlCycle::new(io, &exo).expect("cycle");
    let (report, allocations) = run_counted(&mut c, &ch);
    assert_eq!(
        allocations, 0,
        "allocations in the running loop with six axes"
    );
    assert!(report.stopped_safely, "{report:?}");
}

/// Two buses (`config/exo-2bus.toml`: two axes on each, one SYNC per bus): tracking, a sensor drop on the
/// second bus's axis stopping all four, the group reset and enable; then the real loop on both buses.
fn two_buses_allocate_nothing() {
    use sead::rt::supervisor::State;
    let two = Settings::parse(include_str!("../config/exo-2bus.toml")).expect("exo-2bus.toml");
    let faults: FaultsConfig =
        toml::from_str("[drop_sensor]\nfrom_s = 3.0\nto_s = 3.5\n").expect("faults");
    let buses = app::sim_buses(&two, 1, 3, faults).expect("sim");
    let ch = Channels::new(256);
    let io = tapped(
        app::can_actuators_on(buses, &two, os::now_ns).expect("actuators"),
        &ch,
    );
    assert_eq!(io.buses(), 2);
    let mut c = ControlCycle::new(io, &two).expect("cycle");
    let mut k = 0;
    let mut run = |c: &mut ControlCycle<_>, n: u64| {
        for _ in 0..n {
            c.step(k * 1_000_000, false, &ch);
            k += 1;
            while ch.telemetry.pop().is_some() {}
        }
    };
    run(&mut c, 1500);
    let counted_from = alloc::total();
    run(&mut c, 1600);
    let all_faulted = c.states().all(|s| s.fault().is_some());
    run(&mut c, 1500);
    ch.queue(2, sead::rt::lease::LOCAL, 0, Command::Reset)
        .expect("queue");
    run(&mut c, 300);
    ch.queue(3, sead::rt::lease::LOCAL, 0, Command::Enable)
        .expect("queue");
    run(&mut c, 500);
    let allocations = alloc::total().saturating_sub(counted_from);
    assert_eq!(
        allocations, 0,
        "allocations with two buses through a fault, reset and enable"
    );
    assert!(
        all_faulted,
        "every axis of both buses in fault after the drop on one"
    );
    assert!(c.states().all(|s| s == State::Enabled));

    let buses = app::sim_buses(&two, 1, 0, FaultsConfig::default()).expect("sim");
    let ch = Channels::new(256);
    let io = tapped(
        app::can_actuators_on(buses, &two, os::now_ns).expect("actuators"),
        &ch,
    );
    let mut c = ControlCycle::new(io, &two).expect("cycle");
    let (report, allocations) = run_counted(&mut c, &ch);
    assert_eq!(
        allocations, 0,
        "allocations in the running loop on two buses"
    );
    assert!(report.stopped_safely, "{report:?}");
}

/// One test, so that no other test thread allocates while this one counts.
#[test]
fn the_loop_allocates_nothing_after_start_up() {
    let s = settings();
    stepped_cycles_allocate_nothing(
        app::can_actuators(sim_bus(&s), &s, os::now_ns).expect("actuators"),
        "CANopen over the embedded simulator",
    );
    stepped_cycles_allocate_nothing(
        app::can_actuators(recorded(11_000), &s, os::now_ns).expect("actuators"),
        "CANopen over a replayed recording",
    );
    lifecycle_allocates_nothing(&s);
    six_axes_allocate_nothing();
    two_buses_allocate_nothing();

    // The real loop (sleep on the absolute grid, histograms, telemetry, safe stop) likewise.
    let (mut c, ch) = cycle(app::can_actuators(sim_bus(&s), &s, os::now_ns).expect("actuators"));
    let (report, allocations) = run_counted(&mut c, &ch);
    assert_eq!(allocations, 0, "allocations in the running loop");
    assert!(report.stopped_safely, "{report:?}");
    assert!(report.cycles >= 2500);
    assert!(
        ch.status.telemetry_dropped.load(Relaxed) > 0,
        "nobody drained telemetry: drops are counted"
    );
    assert_eq!(ch.status.wake_latency.count(), ch.status.compute.count());
    let tapped = std::iter::from_fn(|| ch.frames.pop()).count() as u64;
    assert!(
        tapped > report.cycles * 3,
        "{tapped} frames tapped in {} cycles",
        report.cycles
    );

    // The running loop on the replayed recording: the drive's replayed statusword never confirms the
    // disable, so only the allocations are judged.
    let (mut c, ch) = cycle(app::can_actuators(recorded(3000), &s, os::now_ns).expect("actuators"));
    let (_, allocations) = run_counted(&mut c, &ch);
    assert_eq!(
        allocations, 0,
        "allocations in the running loop on a replayed recording"
    );
}
