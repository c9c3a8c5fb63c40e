//! Several CAN buses in one loop (`config/exo-2bus.toml`: four axes on two embedded simulated buses, the
//! same node and frame ids on both): the `[[bus]]` tables and what validation refuses; every axis enabled and
//! tracking with the single-axis RMSE, one SYNC per bus each cycle; a sensor fault on the second bus's axis
//! stops the axes of both buses in the same cycle (policy "all"); `sead --check` prints each bus's budget
//! and refuses the bus that does not fit, naming it.

use sead::io::actuator::{ActuatorIo, Axis};
use sead::io::can::Bus;
use sead::io::can_actuators::CanActuators;
use sead::io::canopen::nmt::is_sync;
use sead::os;
use sead::rt::channels::{Channels, Sample};
use sead::rt::cycle::ControlCycle;
use sead::rt::supervisor::Fault;
use sead::service::app;
use sead::service::config::Settings;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;

const PERIOD_NS: u64 = 1_000_000;
const TWO_BUS: &str = include_str!("../config/exo-2bus.toml");
/// Cycle 2999 is the first to see a fault scheduled at 3 s (the lockstep plant is a period ahead).
const FAULT_AT_CYCLE: u64 = 2_999;
/// knee_r: the second axis of the second bus.
const FAULTY: usize = 3;

type Loop = ControlCycle<CanActuators<SimBus>>;

fn settings() -> Settings {
    Settings::parse(TWO_BUS).expect("exo-2bus.toml")
}

fn build(s: &Settings, faults: &str) -> (Loop, Channels) {
    let faults: FaultsConfig = toml::from_str(faults).expect("fault schedule");
    let buses = app::sim_buses(s, 1, FAULTY, faults).expect("sim");
    let io = app::can_actuators_on(buses, s, os::now_ns).expect("actuators");
    (ControlCycle::new(io, s).expect("cycle"), Channels::new(16))
}

fn rmse(samples: &[Sample]) -> f64 {
    let sum: f64 = samples.iter().map(|s| (s.ref_n - s.force_n).powi(2)).sum();
    (sum / samples.len() as f64).sqrt()
}

fn refused(text: &str) -> String {
    Settings::parse(text).expect_err("refused").to_string()
}

#[test]
fn two_bus_tables_put_each_axis_on_its_bus_and_validation_names_the_problem() {
    let s = settings();
    assert_eq!(s.buses.len(), 2);
    assert_eq!(
        (s.buses[0].name.as_str(), s.buses[1].name.as_str()),
        ("left", "right")
    );
    let on: Vec<usize> = s.axes.iter().map(|a| a.bus).collect();
    assert_eq!(on, [0, 0, 1, 1]);
    assert_eq!(s.buses[1].collect_deadline.as_micros(), 300);
    // The same node id on two buses is two drives; on one bus it is a collision.
    let same_bus = TWO_BUS.replacen("bus = \"right\"", "bus = \"left\"", 1);
    let e = refused(&same_bus);
    assert!(
        e.contains("axis hip_r") && e.contains("COB-ID collision") && e.contains("on bus left"),
        "{e}"
    );
    let e = refused(&TWO_BUS.replacen("bus = \"right\"", "bus = \"middle\"", 1));
    assert!(
        e.contains("axis.bus = middle") && e.contains("no such bus"),
        "{e}"
    );
    let e = refused(&TWO_BUS.replacen("bus = \"left\"\n", "", 1));
    assert!(
        e.contains("axis hip_l") && e.contains("every [[axis]] names its bus"),
        "{e}"
    );
    // Every axis on the left: the right bus has none.
    let e = refused(
        &TWO_BUS
            .replace("bus = \"right\"", "bus = \"left\"")
            .replace(
                "name = \"hip_r\"\nbus = \"left\"\nnode_id = 1\nsensor_frame_id = 0x120",
                "name = \"hip_r\"\nbus = \"left\"\nnode_id = 3\nsensor_frame_id = 0x122",
            )
            .replace(
                "name = \"knee_r\"\nbus = \"left\"\nnode_id = 2\nsensor_frame_id = 0x121",
                "name = \"knee_r\"\nbus = \"left\"\nnode_id = 4\nsensor_frame_id = 0x123",
            ),
    );
    assert!(
        e.contains("bus.name = right") && e.contains("no [[axis]]"),
        "{e}"
    );
    let e = refused(&TWO_BUS.replacen("name = \"right\"", "name = \"left\"", 1));
    assert!(e.contains("bus.name = left: duplicate"), "{e}");
    let e = refused(&TWO_BUS.replacen(
        "name = \"right\"\nkind = \"sim\"",
        "name = \"right\"\nkind = \"socketcan\"\niface = \"vcan1\"",
        1,
    ));
    assert!(e.contains("every [[bus]] is of one kind"), "{e}");
    let e =
        refused(&TWO_BUS.replacen("collect_deadline_us = 300", "collect_deadline_us = 1000", 1));
    assert!(
        e.contains("bus.collect_deadline_us = 1000") && e.contains("bus right"),
        "{e}"
    );
    // A [[bus]] without a name cannot be named by an axis.
    let e = refused(&TWO_BUS.replacen("name = \"right\"\n", "", 1));
    assert!(e.contains("every [[bus]] needs a name"), "{e}");
}

/// A bus that counts the SYNCs sent on it.
struct CountingSyncs {
    inner: SimBus,
    syncs: u64,
}

impl Bus for CountingSyncs {
    fn send(&mut self, f: &sead::io::can::frame::CanFrame) -> Result<(), sead::io::can::BusError> {
        if is_sync(f) {
            self.syncs += 1;
        }
        self.inner.send(f)
    }
    fn try_recv(&mut self) -> Result<Option<sead::io::can::Received>, sead::io::can::BusError> {
        self.inner.try_recv()
    }
    fn wait(&mut self, t: std::time::Duration) -> Result<bool, sead::io::can::BusError> {
        self.inner.wait(t)
    }
}

#[test]
fn four_axes_on_two_buses_enabled_and_tracking_with_the_single_axis_rmse() {
    let single = Settings::parse(include_str!("../config/exo-sim.toml")).expect("exo-sim");
    // The single-axis reference: config/sim.toml's loop on one simulated axis.
    let one_axis = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
    let mut one = sead_test_support::inproc::sim_cycle(&one_axis, FaultsConfig::default());
    let ch1 = Channels::new(16);
    let trace: Vec<Sample> = (0..4000)
        .map(|k| one.step(k * PERIOD_NS, false, &ch1))
        .collect();
    let reference = rmse(&trace[2000..]);
    assert!(single.axes.len() == 6);

    let s = settings();
    let buses: Vec<CountingSyncs> = app::sim_buses(&s, 1, 0, FaultsConfig::default())
        .expect("sim")
        .into_iter()
        .map(|inner| CountingSyncs { inner, syncs: 0 })
        .collect();
    let io = app::can_actuators_on(buses, &s, os::now_ns).expect("actuators");
    assert_eq!(io.buses(), 2);
    assert_eq!(io.bus_at(0).expect("left").inner.nodes().len(), 2);
    assert_eq!(io.bus_at(1).expect("right").inner.nodes().len(), 2);
    let mut c = ControlCycle::new(io, &s).expect("cycle");
    let ch = Channels::new(16);
    let cycles: Vec<Vec<Sample>> = (0..4000)
        .map(|k| {
            c.step(k * PERIOD_NS, false, &ch);
            c.samples().to_vec()
        })
        .collect();
    // One SYNC per bus and cycle.
    assert_eq!(c.io().bus_at(0).expect("left").syncs, 4000);
    assert_eq!(c.io().bus_at(1).expect("right").syncs, 4000);
    for (i, a) in s.axes.iter().enumerate() {
        let axis: Vec<Sample> = cycles[2000..].iter().map(|k| k[i]).collect();
        assert!(
            axis.iter().all(|x| x.state.name() == "enabled"),
            "{} enabled throughout",
            a.name
        );
        let e = rmse(&axis);
        println!(
            "{} (bus {}): RMSE {e:.4} N (single axis {reference:.4} N)",
            a.name, s.buses[a.bus].name
        );
        assert!(
            (e - reference).abs() <= 0.1 * reference,
            "{}: RMSE {e:.4} N vs the single axis' {reference:.4} N",
            a.name
        );
    }
}

#[test]
fn a_sensor_fault_on_one_bus_stops_the_axes_of_both_buses_in_the_same_cycle() {
    let s = settings();
    let (mut c, ch) = build(&s, "[drop_sensor]\nfrom_s = 3.0\nto_s = 3.5\n");
    for k in 0..FAULT_AT_CYCLE {
        c.step(k * PERIOD_NS, false, &ch);
    }
    assert!(
        c.samples()
            .iter()
            .all(|x| x.state.name() == "enabled" && x.cmd_nm != 0.0),
        "every axis tracking before the fault"
    );
    let mut cycles = Vec::new();
    let mut idle = vec![None; s.axes.len()];
    for j in 0..300u64 {
        c.step((FAULT_AT_CYCLE + j) * PERIOD_NS, false, &ch);
        cycles.push(c.samples().to_vec());
        for (i, slot) in idle.iter_mut().enumerate() {
            let d = c.io().feedback(Axis::new(i).expect("axis")).drive;
            if slot.is_none() && !d.torque_enabled {
                *slot = Some(j);
            }
        }
    }
    let fault = cycles
        .iter()
        .position(|k| k[FAULTY].state.fault().is_some())
        .expect("the faulty axis latched a fault");
    assert_eq!(
        cycles[fault][FAULTY].state.fault(),
        Some(Fault::SensorStale)
    );
    assert!(fault <= 2, "sensor-stale within 2 cycles ({fault})");
    for (i, a) in s.axes.iter().enumerate() {
        let f = cycles.iter().position(|k| k[i].state.fault().is_some());
        println!(
            "{} (bus {}): fault at +{f:?}, drive idle at +{:?}",
            a.name, s.buses[a.bus].name, idle[i]
        );
        assert_eq!(f, Some(fault), "{}: in fault in the same cycle", a.name);
        assert!(
            cycles[fault..].iter().all(|k| k[i].cmd_nm == 0.0),
            "{}: zero torque from the fault on",
            a.name
        );
        if i != FAULTY {
            assert_eq!(
                cycles[fault][i].state.fault(),
                Some(Fault::PeerFault),
                "{}",
                a.name
            );
        }
        let d = idle[i].expect("drive disabled") as usize;
        assert!(
            d <= fault + 2,
            "{}: drive off by +{d} (fault at +{fault})",
            a.name
        );
    }
}

/// `sead --check` on `text`: success, stdout, stderr.
fn check(text: &str, name: &str) -> (bool, String, String) {
    sead_test_support::process::sead_check(&format!("2bus-{name}"), text)
}

/// exo-2bus.toml on two SocketCAN interfaces, with `extra` more axes on the right bus.
fn on_vcan(extra: usize, right_deadline_us: u32) -> String {
    let mut text = TWO_BUS
        .replacen(
            "name = \"left\"\nkind = \"sim\"\nseed = 1",
            "name = \"left\"\nkind = \"socketcan\"\niface = \"vcan0\"\ncollect_deadline_us = 620",
            1,
        )
        .replacen(
            "name = \"right\"\nkind = \"sim\"\ncollect_deadline_us = 300",
            &format!("name = \"right\"\nkind = \"socketcan\"\niface = \"vcan1\"\ncollect_deadline_us = {right_deadline_us}"),
            1,
        )
        .replace("enable_on_start = true", "enable_on_start = false");
    for i in 0..extra {
        text.push_str(&format!(
            "\n[[axis]]\nname = \"extra{i}\"\nbus = \"right\"\nnode_id = {}\nsensor_frame_id = {}\n",
            3 + i,
            0x122 + i
        ));
    }
    text
}

#[test]
fn sead_check_prints_the_budget_of_each_bus_and_refuses_the_one_that_does_not_fit() {
    let (ok, out, err) = check(&on_vcan(0, 620), "fits");
    assert!(ok, "{out}{err}");
    assert!(
        out.contains("bus left (vcan0) at 1000000 bit/s")
            && out.contains("bus right (vcan1) at 1000000 bit/s"),
        "{out}"
    );
    assert_eq!(
        out.matches("SYNC 55 + 2 × TPDO1 135 + sensor frames 270 = 595 bits")
            .count(),
        2,
        "{out}"
    );
    assert!(out.contains("axis hip_r: bus right, node 1"), "{out}");
    // The right bus with its deadline too early: that bus is named, with its own key.
    let (ok, out, err) = check(&on_vcan(0, 500), "early");
    assert!(!ok, "{out}");
    assert!(
        out.contains("set bus.collect_deadline_us of bus right between 595 and 681"),
        "{out}"
    );
    assert!(
        err.contains("do not fit on the CAN bus right (vcan1)"),
        "{err}"
    );
    // Three axes on the right bus fit at no deadline; the left bus still fits.
    let (ok, out, err) = check(&on_vcan(1, 620), "three");
    assert!(!ok, "{out}");
    assert!(
        out.contains("bus right (vcan1) at 1000000 bit/s (1.000 µs/bit), 3 axes"),
        "{out}"
    );
    assert!(out.contains("at any collect deadline"), "{out}");
    assert!(
        err.contains("do not fit on the CAN bus right (vcan1)") && !err.contains("left"),
        "{err}"
    );
}

/// Cycles from the first cycle that sees a fault scheduled at 3 s, per axis: (fault, fault name).
fn faults_after(s: &Settings, faults: &str, n: u64) -> Vec<Vec<Sample>> {
    let (mut c, ch) = build(s, faults);
    for k in 0..FAULT_AT_CYCLE {
        c.step(k * PERIOD_NS, false, &ch);
    }
    assert!(c.samples().iter().all(|x| x.state.name() == "enabled"));
    (0..n)
        .map(|j| {
            c.step((FAULT_AT_CYCLE + j) * PERIOD_NS, false, &ch);
            c.samples().to_vec()
        })
        .collect()
}

#[test]
fn bus_off_on_one_bus_stops_every_axis_whatever_the_policy() {
    const BUS_OFF: &str = "[error_frames]\nat_s = 3.0\ncount = 1\nkind = \"bus-off\"\n";
    for policy in ["all", "per-axis"] {
        let s = Settings::parse(&TWO_BUS.replace(
            "fault_policy = \"all\"",
            &format!("fault_policy = \"{policy}\""),
        ))
        .expect("config");
        let cycles = faults_after(&s, BUS_OFF, 50);
        let first = cycles
            .iter()
            .position(|k| k[FAULTY].state.fault().is_some())
            .expect("the bus-off is seen");
        for (i, a) in s.axes.iter().enumerate() {
            let f = cycles.iter().position(|k| k[i].state.fault().is_some());
            let name = f.and_then(|f| cycles[f][i].state.fault());
            println!(
                "{policy}: {} (bus {}): {name:?} at +{f:?}",
                a.name, s.buses[a.bus].name
            );
            assert_eq!(
                f,
                Some(first),
                "{policy}: {} in fault in the same cycle",
                a.name
            );
            assert!(
                cycles[first..].iter().all(|k| k[i].cmd_nm == 0.0),
                "{policy}: {} at zero torque",
                a.name
            );
        }
        assert_eq!(cycles[first][FAULTY].state.fault(), Some(Fault::LinkError));
    }
}
