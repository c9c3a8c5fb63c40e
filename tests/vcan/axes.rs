//! Two axes on vcan0 (`config/exo-vcan.toml`) against `sea-sim run --axes 2`: the daemon's control cycle with
//! two CiA 402 drives and two sensor boards on one bus, one SYNC per cycle; both enabled and tracking like
//! the same two axes in-process; a drive fault on one (`--drive-fault 'axis = 2, ...'`) stops both in the
//! same cycle (`fault_policy = "all"`). Stepped on the simulator's lockstep grid with a slowed collect clock,
//! as `daemon.rs` does (the guest is slow and stalls).

use sead::io::actuator::{ActuatorIo, Axis};
use sead::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use sead::io::can_actuators::CanActuators;
use sead::os;
use sead::rt::channels::{Channels, Sample};
use sead::rt::cycle::ControlCycle;
use sead::rt::supervisor::{Fault, State};
use sead::service::app;
use sead::service::config::Settings;
use sead::service::simulated::sim_params_all;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;

use sead_test_support::vcan::{IFACE, SeaSim};

const MS: u64 = 1_000_000;

fn settings() -> Settings {
    let text = include_str!("../../config/exo-vcan.toml")
        .replace("collect_deadline_us = 640", "collect_deadline_us = 900")
        .replace("master_heartbeat_ms = 10", "master_heartbeat_ms = 1")
        .replace("master_timeout_ms = 50", "master_timeout_ms = 5000");
    Settings::parse(&text).expect("exo-vcan.toml")
}

fn slow_now() -> u64 {
    os::now_ns() / 1000
}

/// Every axis' samples of each cycle.
fn run<A: ActuatorIo>(
    c: &mut ControlCycle<A>,
    ch: &Channels,
    from: u64,
    n: u64,
) -> Vec<Vec<Sample>> {
    (from..from + n)
        .map(|k| {
            c.step(k * MS, false, ch);
            while ch.telemetry.pop().is_some() {}
            c.samples().to_vec()
        })
        .collect()
}

fn rmse(cycles: &[Vec<Sample>], axis: usize) -> f64 {
    (cycles
        .iter()
        .map(|k| (k[axis].ref_n - k[axis].force_n).powi(2))
        .sum::<f64>()
        / cycles.len() as f64)
        .sqrt()
}

fn vcan_cycle(extra: &[&str]) -> (SeaSim, ControlCycle<CanActuators<SocketCanBus>>) {
    let options = SocketCanOptions {
        receive_own: true,
        ..SocketCanOptions::default()
    };
    let mut bus = SocketCanBus::open(IFACE, &options).expect("open vcan0");
    let args: Vec<&str> = ["--lockstep", "--seed", "1", "--axes", "2"]
        .iter()
        .chain(extra)
        .copied()
        .collect();
    let sim = SeaSim::start(&mut bus, &args);
    let s = settings();
    let mut io = app::can_actuators(bus, &s, slow_now).expect("actuators");
    io.expect_sync_echo();
    (sim, ControlCycle::new(io, &s).expect("cycle"))
}

#[test]
fn two_axes_over_vcan_are_enabled_and_track_like_in_process() {
    let s = settings();
    let sim = SimBus::with_nodes(&sim_params_all(&s, 1, 0, FaultsConfig::default())).expect("sim");
    let io = app::can_actuators(sim, &s, slow_now).expect("actuators");
    let mut inproc = ControlCycle::new(io, &s).expect("cycle");
    let ch = Channels::new(64);
    let local = run(&mut inproc, &ch, 0, 5000);

    let (_sim, mut c) = vcan_cycle(&[]);
    let ch = Channels::new(64);
    let cycles = run(&mut c, &ch, 0, 5000);
    for axis in 0..2 {
        let tail = &cycles[2000..];
        assert!(
            tail.iter().all(|k| k[axis].state == State::Enabled),
            "axis {axis}: {:?}",
            c.states().collect::<Vec<_>>()
        );
        let (over_vcan, inproc) = (rmse(tail, axis), rmse(&local[2000..], axis));
        eprintln!("axis {axis}: RMSE over vcan {over_vcan:.3} N, in-process {inproc:.3} N");
        assert!(
            (over_vcan - inproc).abs() <= 0.25 * inproc + 0.3,
            "axis {axis}: vcan {over_vcan} N vs in-process {inproc} N"
        );
    }
}

#[test]
fn a_drive_fault_on_one_axis_stops_both() {
    let (_sim, mut c) = vcan_cycle(&["--drive-fault", "axis = 2, at_s = 3.0, duration_s = 0.2"]);
    let ch = Channels::new(64);
    let mut cycles = run(&mut c, &ch, 0, 2900);
    assert!(
        cycles[2000..]
            .iter()
            .all(|k| k.iter().all(|s| s.state == State::Enabled)),
        "both enabled before the fault"
    );
    let mut idle = [None; 2];
    for k in 2900..3300 {
        cycles.extend(run(&mut c, &ch, k, 1));
        for (i, slot) in idle.iter_mut().enumerate() {
            let d = c.io().feedback(Axis::new(i).expect("axis")).drive;
            if slot.is_none() && cycles[k as usize][i].state.fault().is_some() && !d.torque_enabled
            {
                *slot = Some(k);
            }
        }
    }
    let first = |i: usize| {
        cycles
            .iter()
            .position(|k| k[i].state.fault().is_some())
            .expect("a fault")
    };
    let (faulty, peer) = (first(1), first(0));
    assert_eq!(faulty, peer, "both in fault in the same cycle");
    assert_eq!(cycles[faulty][1].state.fault(), Some(Fault::DriveFault));
    assert_eq!(cycles[faulty][0].state.fault(), Some(Fault::PeerFault));
    assert!(
        cycles[faulty..]
            .iter()
            .all(|k| k.iter().all(|s| s.cmd_nm == 0.0))
    );
    for (i, d) in idle.iter().enumerate() {
        let d = d.expect("drive off");
        eprintln!("axis {i}: fault at cycle {faulty}, drive off at {d}");
        assert!(
            d as usize <= faulty + 3,
            "axis {i}: drive off at {d}, fault at {faulty}"
        );
    }
}
