//! Several actuators in one loop (`config/exo-sim.toml`: six axes on the embedded simulator, one SYNC, one
//! cycle), in-process and stepped by hand on the simulator's lockstep clock: every axis enabled and
//! tracking with the single-axis RMSE; a sensor fault on one axis under `fault_policy = "all"` → every
//! axis at zero torque within 2 cycles and every drive disabled the next; `"per-axis"` → only that one
//! stops; `on_peer_fault = "hold"` → the others stay enabled and hold their joint positions (impedance);
//! one `setpoints` command sets every axis in the same cycle.

use sead::control::ModeKind;
use sead::io::actuator::{ActuatorIo, Axis, MAX_AXES};
use sead::io::can_actuators::CanActuators;
use sead::os;
use sead::plant::HumanMotion;
use sead::rt::channels::{Channels, Sample};
use sead::rt::command::Command;
use sead::rt::cycle::ControlCycle;
use sead::rt::supervisor::Fault;
use sead::service::app;
use sead::service::config::Settings;
use sead::service::simulated::sim_params_all;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;
use sead_test_support::inproc::sim_cycle;

const PERIOD_NS: u64 = 1_000_000;
const EXO: &str = include_str!("../config/exo-sim.toml");
/// Faults are scheduled at 3 s of simulated time: cycle 2999 is the first to see them (the lockstep plant
/// is one period ahead of the loop's grid).
const FAULT_AT_CYCLE: u64 = 2_999;
const SENSOR_DROP: &str = "[drop_sensor]\nfrom_s = 3.0\nto_s = 3.5\n";
/// The axis the faults are injected on.
const FAULTY: usize = 2;

type Loop = ControlCycle<CanActuators<SimBus>>;

/// exo-sim.toml with its `[group]` keys replaced by `group` (key = value lines).
fn exo(group: &str) -> Settings {
    let text: String = EXO
        .lines()
        .filter(|l| !l.starts_with("fault_policy =") && !l.starts_with("on_peer_fault ="))
        .map(|l| match l {
            "[group]" => format!("[group]\n{group}"),
            l => format!("{l}\n"),
        })
        .collect();
    Settings::parse(&text).expect("exo-sim.toml")
}

fn build(s: &Settings, faults: &str, human: HumanMotion) -> (Loop, Channels) {
    let faults: FaultsConfig = toml::from_str(faults).expect("fault schedule");
    let mut params = sim_params_all(s, 1, FAULTY, faults);
    for p in &mut params {
        p.human = human;
    }
    let bus = SimBus::with_nodes(&params).expect("sim");
    let io = app::can_actuators(bus, s, os::now_ns).expect("actuators");
    (ControlCycle::new(io, s).expect("cycle"), Channels::new(16))
}

/// Step `n` cycles from `from`, collecting every axis' samples per cycle.
fn run(c: &mut Loop, ch: &Channels, from: u64, n: u64) -> Vec<Vec<Sample>> {
    (from..from + n)
        .map(|k| {
            c.step(k * PERIOD_NS, false, ch);
            c.samples().to_vec()
        })
        .collect()
}

fn rmse(samples: &[Sample]) -> f64 {
    let sum: f64 = samples.iter().map(|s| (s.ref_n - s.force_n).powi(2)).sum();
    (sum / samples.len() as f64).sqrt()
}

#[test]
fn exo_sim_has_six_axes_on_distinct_ids() {
    let s = exo("");
    assert_eq!(s.axes.len(), 6);
    assert!(s.axes.len() <= MAX_AXES);
    let (c, _) = build(&s, "", HumanMotion::Fixed);
    assert_eq!(c.io().axes(), 6);
    assert_eq!(c.io().bus().nodes().len(), 6);
}

#[test]
fn six_axes_enabled_and_tracking_with_the_single_axis_rmse() {
    // The single axis of config/sim.toml, same reference, same plant.
    let single = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
    let mut one = sim_cycle(&single, FaultsConfig::default());
    let ch1 = Channels::new(16);
    let trace: Vec<Sample> = (0..4000)
        .map(|k| one.step(k * PERIOD_NS, false, &ch1))
        .collect();
    let reference = rmse(&trace[2000..]);

    let s = exo("");
    let (mut c, ch) = build(&s, "", HumanMotion::Fixed);
    let cycles = run(&mut c, &ch, 0, 4000);
    for (i, a) in s.axes.iter().enumerate() {
        let axis: Vec<Sample> = cycles[2000..].iter().map(|k| k[i]).collect();
        assert!(
            axis.iter()
                .all(|x| x.state.name() == "enabled" && x.axis.index() == i),
            "{} enabled throughout",
            a.name
        );
        assert!(
            axis.iter().any(|x| x.cmd_nm != 0.0),
            "{} commands torque",
            a.name
        );
        let e = rmse(&axis);
        println!("{}: RMSE {e:.4} N (single axis {reference:.4} N)", a.name);
        assert!(
            (e - reference).abs() <= 0.1 * reference,
            "{}: RMSE {e:.4} N vs the single axis' {reference:.4} N",
            a.name
        );
    }
}

/// Cycles (from the injection) at which `axis` first showed a fault, a zero command, an idle drive.
fn stop_of(
    cycles: &[Vec<Sample>],
    c_idle: &[Option<u64>],
    axis: usize,
) -> (Option<u64>, Option<u64>, Option<u64>) {
    let fault = cycles.iter().position(|k| k[axis].state.fault().is_some());
    let zero = cycles.iter().position(|k| k[axis].cmd_nm == 0.0);
    (
        fault.map(|x| x as u64),
        zero.map(|x| x as u64),
        c_idle[axis],
    )
}

/// Run to the fault, then `n` cycles, noting when each axis' drive stopped taking torque.
fn through_the_fault(
    s: &Settings,
    human: HumanMotion,
    n: u64,
) -> (Loop, Channels, Vec<Vec<Sample>>, Vec<Option<u64>>) {
    let (mut c, ch) = build(s, SENSOR_DROP, human);
    let before = run(&mut c, &ch, 0, FAULT_AT_CYCLE);
    assert!(
        before
            .last()
            .expect("ran")
            .iter()
            .all(|x| x.state.name() == "enabled" && x.cmd_nm != 0.0),
        "every axis tracking before the fault"
    );
    let mut idle = vec![None; s.axes.len()];
    let mut cycles = Vec::new();
    for j in 0..n {
        c.step((FAULT_AT_CYCLE + j) * PERIOD_NS, false, &ch);
        cycles.push(c.samples().to_vec());
        for (i, slot) in idle.iter_mut().enumerate() {
            let d = c.io().feedback(Axis::new(i).expect("axis")).drive;
            if slot.is_none() && !d.torque_enabled {
                *slot = Some(j);
            }
        }
    }
    (c, ch, cycles, idle)
}

#[test]
fn a_sensor_fault_on_one_axis_stops_all_six_in_the_same_cycle() {
    let s = exo("");
    let (_, _, cycles, idle) = through_the_fault(&s, HumanMotion::Fixed, 300);
    let (fault, zero, _) = stop_of(&cycles, &idle, FAULTY);
    let fault = fault.expect("the faulty axis latched a fault");
    assert_eq!(
        cycles[fault as usize][FAULTY].state.fault(),
        Some(Fault::SensorStale)
    );
    assert!(
        fault <= 2,
        "sensor-stale within 2 cycles of the drop ({fault})"
    );
    for (i, a) in s.axes.iter().enumerate() {
        let (f, z, d) = stop_of(&cycles, &idle, i);
        println!(
            "{}: fault at +{f:?}, zero torque at +{z:?}, drive idle at +{d:?}",
            a.name
        );
        assert_eq!(f, Some(fault), "{}: in fault in the same cycle", a.name);
        assert!(
            z.expect("zero torque") <= 2,
            "{}: zero torque within 2 cycles",
            a.name
        );
        assert!(
            z <= zero.max(Some(fault)),
            "{}: zero torque no later than the faulty axis",
            a.name
        );
        assert!(
            cycles[fault as usize..].iter().all(|k| k[i].cmd_nm == 0.0),
            "{} stays at zero",
            a.name
        );
        if i != FAULTY {
            assert_eq!(
                cycles[fault as usize][i].state.fault(),
                Some(Fault::PeerFault)
            );
        }
        // The disable goes out in the cycle after the zero torque; the drive reports it one cycle later.
        let d = d.expect("drive disabled");
        assert!(
            d <= fault + 2,
            "{}: drive off by +{d} (fault at +{fault})",
            a.name
        );
    }
}

#[test]
fn per_axis_policy_stops_only_the_faulted_axis() {
    let s = exo("fault_policy = \"per-axis\"\n");
    let (_, _, cycles, idle) = through_the_fault(&s, HumanMotion::Fixed, 300);
    assert!(idle[FAULTY].is_some(), "the faulted axis stopped");
    for (i, a) in s.axes.iter().enumerate().filter(|(i, _)| *i != FAULTY) {
        assert_eq!(idle[i], None, "{}: drive still enabled", a.name);
        assert!(
            cycles.iter().all(|k| k[i].state.name() == "enabled"),
            "{} enabled throughout",
            a.name
        );
        assert!(
            cycles[100..].iter().any(|k| k[i].cmd_nm != 0.0),
            "{} still tracking",
            a.name
        );
    }
}

/// The peers' largest joint excursion (true plant angle, rad) from where they were at the fault, over
/// `n` cycles after it, under `reaction`.
fn peer_drift(reaction: &str, n: u64) -> (Vec<f64>, Vec<Vec<Sample>>) {
    let s = exo(&format!(
        "fault_policy = \"all\"\non_peer_fault = \"{reaction}\"\nhold_stiffness_nm_per_rad = 20.0\n"
    ));
    // The wearer keeps the joints at 0 until 3.2 s (0.2 s after the fault), then pulls them to 0.3 rad.
    let human = HumanMotion::MoveBetween {
        q_a_rad: 0.0,
        q_b_rad: 0.3,
        dwell_s: 3.2,
        move_s: 0.5,
    };
    let (mut c, ch) = build(&s, SENSOR_DROP, human);
    run(&mut c, &ch, 0, FAULT_AT_CYCLE);
    let q = |c: &Loop, i: usize| c.io().bus().nodes()[i].plant().state().joint_angle_rad;
    let at_fault: Vec<f64> = (0..s.axes.len()).map(|i| q(&c, i)).collect();
    let mut drift = vec![0.0f64; s.axes.len()];
    let mut cycles = Vec::new();
    for j in 0..n {
        c.step((FAULT_AT_CYCLE + j) * PERIOD_NS, false, &ch);
        cycles.push(c.samples().to_vec());
        for (i, d) in drift.iter_mut().enumerate() {
            *d = d.max((q(&c, i) - at_fault[i]).abs());
        }
    }
    (drift, cycles)
}

#[test]
fn on_peer_fault_hold_keeps_the_others_enabled_holding_their_positions() {
    let (hold, cycles) = peer_drift("hold", 1000);
    let (free, _) = peer_drift("zero-force", 1000);
    for i in (0..6).filter(|&i| i != FAULTY) {
        println!(
            "axis {i}: drift over 1 s after the fault: hold {:.4} rad, zero force {:.4} rad",
            hold[i], free[i]
        );
        assert!(
            cycles
                .iter()
                .skip(2)
                .all(|k| k[i].state.name() == "enabled" && k[i].mode == ModeKind::Impedance),
            "axis {i} enabled in impedance"
        );
        assert!(free[i] > 0.2, "axis {i}: zero force follows the wearer");
        assert!(
            hold[i] < 0.7 * free[i],
            "axis {i}: hold keeps the joint nearer its position at the fault"
        );
    }
    assert!(
        cycles.iter().skip(2).all(|k| k[FAULTY].cmd_nm == 0.0),
        "the faulted axis stopped"
    );
}

#[test]
fn one_setpoints_command_sets_every_axis_in_the_same_cycle() {
    let s = exo("");
    let (mut c, ch) = build(&s, "", HumanMotion::Fixed);
    run(&mut c, &ch, 0, 1500);
    let mut forces = [None; MAX_AXES];
    for (i, f) in forces.iter_mut().enumerate().take(6) {
        *f = Some(5.0 + i as f64);
    }
    ch.queue(7, sead::rt::lease::LOCAL, 0, Command::Setpoints(forces))
        .expect("queue");
    let cycles = run(&mut c, &ch, 1500, 1500);
    assert!(ch.acks.pop().is_some_and(|a| a.id == 7 && a.result.is_ok()));
    for i in 0..6 {
        let last = cycles.last().expect("ran")[i];
        assert!(
            (last.ref_n - (5.0 + i as f64)).abs() < 1e-6,
            "axis {i} reference {} N",
            last.ref_n
        );
        assert!(
            (last.force_n - last.ref_n).abs() < 2.0,
            "axis {i} tracks it"
        );
    }
}
