//! The daemon's control cycle — the very code the 1 kHz loop runs — against `sea-sim run` over vcan0, only the
//! bus differs from the embedded simulator. The simulator runs lockstep (its plant advances one period per
//! SYNC), so the cycle is stepped on its grid as fast as the machine allows; its collect deadline is read on a
//! clock slowed 1000x: the emulated guest is 15-20x slower than the host and, on a loaded host, stalls for a
//! hundred ms and more; a frame that misses its cycle's deadline is late and not used by the next cycle, so the
//! deadline has to cover a stall.

use sead::io::actuator::ActuatorIo;
use sead::io::can::Bus;
use sead::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use sead::io::can_actuators::CanActuators;
use sead::os;
use sead::rt::channels::{Channels, Sample};
use sead::rt::cycle::ControlCycle;
use sead::rt::supervisor::{Fault, State};
use sead::service::app;
use sead::service::config::Settings;
use sead::service::simulated::sim_params;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;

use sead_test_support::vcan::{IFACE, SeaSim};

const MS: u64 = 1_000_000;

fn settings() -> Settings {
    let text = include_str!("../../config/vcan.toml")
        .replace("collect_deadline_us = 500", "collect_deadline_us = 900")
        // The cycle is stepped on its own grid, slower than real time in the guest, and the drive
        // watches sead's heartbeat on the simulator's clock: one heartbeat per cycle, a guest-sized timeout.
        .replace("master_heartbeat_ms = 10", "master_heartbeat_ms = 1")
        .replace("master_timeout_ms = 50", "master_timeout_ms = 5000");
    Settings::parse(&text).expect("vcan.toml")
}

/// The cycle on CANopen over vcan0 as the daemon builds it (the SYNC's echo marks this cycle's frames).
fn vcan_cycle(bus: SocketCanBus, s: &Settings) -> ControlCycle<CanActuators<SocketCanBus>> {
    let mut io = app::can_actuators(bus, s, slow_now).expect("actuators");
    io.expect_sync_echo();
    ControlCycle::new(io, s).expect("cycle")
}

/// The cycle on CANopen over `bus`, as the settings say.
fn cycle<B: Bus>(bus: B, s: &Settings) -> ControlCycle<CanActuators<B>> {
    let io = app::can_actuators(bus, s, slow_now).expect("actuators");
    ControlCycle::new(io, s).expect("cycle")
}

fn slow_now() -> u64 {
    os::now_ns() / 1000
}

/// `sea-sim run` on vcan0, lockstep with the seed of the in-process run.
fn start(extra: &[&str]) -> (SeaSim, SocketCanBus) {
    // As the daemon opens it: its own SYNC comes back, to tell this cycle's frames from earlier ones.
    let options = SocketCanOptions {
        receive_own: true,
        ..SocketCanOptions::default()
    };
    let mut bus = SocketCanBus::open(IFACE, &options).expect("open vcan0");
    let args: Vec<&str> = ["--lockstep", "--seed", "1"]
        .iter()
        .chain(extra)
        .copied()
        .collect();
    let sim = SeaSim::start(&mut bus, &args);
    (sim, bus)
}

fn run<A: ActuatorIo>(c: &mut ControlCycle<A>, ch: &Channels, from: u64, n: u64) -> Vec<Sample> {
    (from..from + n)
        .map(|k| {
            let s = c.step(k * MS, false, ch);
            while ch.telemetry.pop().is_some() {}
            s
        })
        .collect()
}

/// `run` from `from` on, until the actuator stopped at or after cycle `cut` and `after` cycles more ran (at
/// most `max` cycles). Without the sensor stream every cycle waits out its whole collect deadline, 0.9 s
/// on the slowed clock: cycles beyond what the test reads cost the suite a second each. (That the fault
/// then latches with zero torque for as long as it lasts is the host's tests' to show:
/// `rt::cycle::tests::losing_the_sensor_stream_zeroes_torque_within_the_stale_budget`, the supervisor's.)
fn run_until_stopped<A: ActuatorIo>(
    c: &mut ControlCycle<A>,
    ch: &Channels,
    from: u64,
    max: u64,
    cut: u64,
    after: usize,
) -> Vec<Sample> {
    let mut samples = Vec::new();
    let mut left = None;
    for k in from..from + max {
        let s = run(c, ch, k, 1)[0];
        if left.is_none() && s.cycle >= cut && s.state != State::Enabled {
            left = Some(after);
        }
        samples.push(s);
        match left.as_mut() {
            Some(0) => break,
            Some(n) => *n -= 1,
            None => {}
        }
    }
    samples
}

fn rmse(samples: &[Sample]) -> f64 {
    (samples
        .iter()
        .map(|s| (s.ref_n - s.force_n).powi(2))
        .sum::<f64>()
        / samples.len() as f64)
        .sqrt()
}

#[test]
fn daemon_tracks_a_sine_over_vcan_like_in_process() {
    let s = settings();
    let ch = Channels::new(64);
    let sim = SimBus::new(&sim_params(&s, 1, FaultsConfig::default())).expect("sim");
    let mut inproc = cycle(sim, &s);
    let local = rmse(&run(&mut inproc, &ch, 0, 6000)[2000..]);

    let (_sim, bus) = start(&[]);
    let mut c = vcan_cycle(bus, &s);
    c.io_mut()
        .measure_from_kernel_timestamps(os::realtime_now_ns);
    let ch = Channels::new(64);
    let samples = run(&mut c, &ch, 0, 6000);
    // Frame-to-command from the kernel's receive stamps: measured here, judged only on the host.
    let f2c = ch.status.frame_to_command.percentiles();
    assert!(
        ch.status.frame_to_command.count() > 5000,
        "every running cycle is measured"
    );
    eprintln!("frame-to-command over vcan (kernel stamps): {f2c:?}");
    let tail = &samples[2000..];
    assert!(
        tail.iter().all(|s| s.state == State::Enabled),
        "{:?}",
        c.state()
    );
    let peak = tail.iter().map(|s| s.ref_n.abs()).fold(0.0, f64::max);
    assert!(peak > 19.0, "tracking the configured sine, peak {peak}");
    let over_vcan = rmse(tail);
    eprintln!("RMSE over vcan {over_vcan:.3} N, in-process {local:.3} N");
    assert!(
        (over_vcan - local).abs() <= 0.25 * local + 0.3,
        "vcan {over_vcan} N vs in-process {local} N"
    );
}

/// From the cycle the stream was cut on: the first cycle without a sensor frame and the first cycle that
/// stopped the actuator. (A frame late by a guest stall before the cut is not the loss under test.)
fn loss_and_stop(samples: &[Sample], cut: u64) -> (usize, usize) {
    let lost = samples
        .iter()
        .position(|s| !s.sensor_fresh && s.cycle >= cut)
        .expect("a lost stream");
    let stop = samples
        .iter()
        .position(|s| s.state != State::Enabled && s.cycle >= cut)
        .expect("a stop");
    (lost, stop)
}

#[test]
fn a_dropped_sensor_stream_faults_with_zero_torque_within_two_cycles() {
    let s = settings();
    let ch = Channels::new(64);
    let (_sim, bus) = start(&["--drop-sensor", "from_s = 3.0"]);
    let mut c = vcan_cycle(bus, &s);
    let samples = run_until_stopped(&mut c, &ch, 0, 3100, 2900, 3);
    // The simulator drops from its t = 3 s on: cycle 3000 in lockstep, give or take the start-up SYNCs.
    let (lost, stop) = loss_and_stop(&samples, 2900);
    assert!(
        samples[lost - 500..lost]
            .iter()
            .all(|s| s.state == State::Enabled)
    );
    assert!(
        stop <= lost + 1,
        "stream lost at cycle {lost}, stopped at {stop}"
    );
    assert_eq!(samples[stop].state.fault(), Some(Fault::SensorStale));
    assert!(samples[stop..].iter().all(|s| s.cmd_nm == 0.0));
}

#[test]
fn killing_the_simulator_faults_with_zero_torque_within_two_cycles() {
    let s = settings();
    let ch = Channels::new(64);
    let (mut sim, bus) = start(&[]);
    let mut c = vcan_cycle(bus, &s);
    let mut samples = run(&mut c, &ch, 0, 2000);
    sim.kill();
    samples.extend(run_until_stopped(&mut c, &ch, 2000, 20, 2000, 3));
    let (lost, stop) = loss_and_stop(&samples, 2000);
    assert!(
        stop <= lost + 1,
        "stream lost at cycle {lost}, stopped at {stop}"
    );
    assert!(samples[stop].state.fault().is_some());
    assert!(samples[stop..].iter().all(|s| s.cmd_nm == 0.0));
}
