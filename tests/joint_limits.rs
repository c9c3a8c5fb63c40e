//! Joint range of motion and joint speed on the embedded simulator, stepped by hand (simulator clock): a
//! person moves the joint (the plant's `HumanMotion`); outside the range a virtual wall pushes back, beyond
//! the margin it is a fault (`joint-out-of-range`), too fast is a fault (`joint-overspeed`); both zero the
//! torque in the cycle that sees it, disable the drive, and reset once the joint is back.

use sead::io::can_actuators::CanActuators;
use sead::plant::HumanMotion;
use sead::rt::channels::{Channels, Envelope, Sample};
use sead::rt::command::Command;
use sead::rt::cycle::ControlCycle;
use sead::rt::supervisor::{Fault, State};
use sead::service::app;
use sead::service::config::{JointRange, Settings};
use sead::service::simulated::sim_params;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;

const MS: u64 = 1_000_000;

fn ticking() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static T: AtomicU64 = AtomicU64::new(0);
    T.fetch_add(50_000, Ordering::Relaxed)
}

/// The joint dwells at 0 for 1.5 s, moves to 0.4 rad in 0.4 s, dwells, moves back.
const MOVE: HumanMotion = HumanMotion::MoveBetween {
    q_a_rad: 0.0,
    q_b_rad: 0.4,
    dwell_s: 1.5,
    move_s: 0.4,
};

struct Rig {
    c: ControlCycle<CanActuators<SimBus>>,
    ch: Channels,
    k: u64,
}

impl Rig {
    fn new(s: &Settings) -> Self {
        let mut p = sim_params(s, 1, FaultsConfig::default());
        p.human = MOVE;
        let bus = SimBus::new(&p).expect("sim");
        let io = app::can_actuators(bus, s, ticking).expect("actuators");
        Self {
            c: ControlCycle::new(io, s).expect("cycle"),
            ch: Channels::new(64),
            k: 0,
        }
    }

    fn step(&mut self) -> Sample {
        let s = self.c.step(self.k * MS, false, &self.ch);
        self.k += 1;
        while self.ch.telemetry.pop().is_some() {}
        s
    }

    fn send(&mut self, id: u64, command: Command) {
        self.ch
            .commands
            .push(Envelope {
                id,
                client: 1,
                pid: 0,
                disable_seq: 0,
                axis: sead::io::actuator::Axis::FIRST,
                command,
            })
            .expect("queue");
    }
}

fn settings() -> Settings {
    Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml")
}

/// Run until the fault `f` appears; its cycle, the cycles from there to a disabled drive, and whether the
/// fault's cycle already sent zero torque.
fn until_fault(r: &mut Rig, f: Fault, max: u64) -> (u64, Option<u64>, bool) {
    for _ in 0..max {
        let s = r.step();
        if s.state.fault() == Some(f) {
            let at = r.k - 1;
            let zero = s.cmd_nm == 0.0;
            let off = (1..=500).find(|_| {
                r.step();
                r.c.drive_idle()
            });
            return (at, off, zero);
        }
        assert_eq!(s.state.fault(), None, "cycle {}", r.k);
    }
    panic!("no {} within {max} cycles", f.name());
}

#[test]
fn beyond_the_range_is_a_fault_that_resets_once_the_joint_is_back() {
    let mut s = settings();
    s.first_mut().limits.joint = Some(JointRange {
        min_rad: -0.1,
        max_rad: 0.15,
        margin_rad: 0.05,
        wall_nm_per_rad: 2.0,
    });
    let mut r = Rig::new(&s);
    let (at, off, zero) = until_fault(&mut r, Fault::JointOutOfRange, 3000);
    println!(
        "joint-out-of-range at cycle {at} (the joint moves from 0 at 1500): zero torque in that cycle: {zero}; drive disabled {off:?} cycles later"
    );
    assert!(at > 1500, "only once the joint moved: {at}");
    assert!(zero);
    assert!(off.is_some_and(|n| n <= 10), "{off:?}");
    // Refused while the joint is still beyond the range itself (not only the margin); accepted once the
    // person has moved it back inside (after the dwell and the move back), the same process.
    r.send(1, Command::Reset);
    let mut reset_at = None;
    for _ in 0..4000 {
        r.step();
        if let Some(a) = r.ch.acks.pop() {
            if a.result.is_ok() {
                reset_at = Some(r.k);
                break;
            }
            r.send(a.id + 1, Command::Reset);
        }
    }
    println!("reset accepted at cycle {reset_at:?}");
    assert!(reset_at.is_some());
    assert_eq!(r.c.state(), State::Disabled);
    // Once the person has brought the joint back to the middle, enable works again.
    let mut last = r.c.state();
    for _ in 0..400 {
        let st = r.step().state;
        if st != last {
            println!("cycle {}: {:?}", r.k, st);
            last = st;
        }
    }
    r.send(100, Command::Enable);
    for _ in 0..100 {
        r.step();
    }
    let ack = r.ch.acks.pop();
    assert_eq!(
        r.c.state(),
        State::Enabled,
        "enables again, no restart: {ack:?}"
    );
}

#[test]
fn outside_the_range_the_wall_pushes_back() {
    let mut s = settings();
    s.first_mut().limits.joint = Some(JointRange {
        min_rad: -0.1,
        max_rad: 0.1,
        margin_rad: 1.0,
        wall_nm_per_rad: 2.0,
    });
    let mut r = Rig::new(&s);
    for _ in 0..1200 {
        r.step();
    }
    assert_eq!(r.c.state(), State::Enabled);
    r.send(
        1,
        Command::Mode {
            mode: sead::control::ModeKind::ZeroForce,
            stiffness_nm_per_rad: 0.0,
        },
    );
    let mut inside_max = 0.0f64;
    let mut beyond_min = 0.0f64;
    for k in 1200..2200 {
        let s = r.step();
        if (1300..1500).contains(&k) {
            inside_max = inside_max.max(s.ref_n.abs());
        }
        beyond_min = beyond_min.min(s.ref_n);
    }
    println!(
        "zero force: |F_d| ≤ {inside_max:.3} N inside the range, F_d down to {beyond_min:.2} N beyond it"
    );
    assert!(inside_max < 1e-9, "zero force inside the range");
    // q = 0.4 rad is 0.3 rad beyond: F = −2·0.3/0.05 = −12 N at full push.
    assert!(beyond_min < -5.0, "{beyond_min}");
    assert_eq!(r.c.state(), State::Enabled);
}

#[test]
fn too_fast_is_a_fault() {
    let mut s = settings();
    s.first_mut().limits.joint_speed_rad_s = Some(0.5);
    let mut r = Rig::new(&s);
    let (at, off, zero) = until_fault(&mut r, Fault::JointOverspeed, 3000);
    println!(
        "joint-overspeed at cycle {at} (the joint moves from 0 at 1500, peak ≈ 1.5 rad/s): zero torque in that cycle: {zero}; drive disabled {off:?} cycles later"
    );
    assert!(at > 1500);
    assert!(zero);
    assert!(off.is_some_and(|n| n <= 10), "{off:?}");
}
