//! Force tare on the embedded simulator, stepped by hand: the spring pot's zero is taken from a 0.2 s
//! average with the drive disabled and the joint still; refused while enabled, when the zero found is
//! implausible, or when the joint moves; status shows the zero in use.

use sead::plant::HumanMotion;
use sead::rt::channels::{Ack, CommandError, TareRefusal};
use sead::rt::command::Command;
use sead::rt::supervisor::State;
use sead::service::config::Settings;
use sead::service::simulated::sim_params;
use sead::sim::faults::FaultsConfig;
use sead_test_support::inproc::Stepped;

struct Rig {
    st: Stepped,
    id: u64,
}

sead_test_support::stepped_rig!(Rig, st);

impl Rig {
    /// The simulated spring pot reads `error_n` off the configured zero; the person does `human`.
    fn new(error_n: f64, human: HumanMotion) -> Self {
        let s = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
        let mut p = sim_params(&s, 1, FaultsConfig::default());
        p.sensors.spring_pot_offset_lsb += error_n / s.first().sensor.params.spring.scale;
        p.human = human;
        let r = Self {
            st: Stepped::up(&s, &p),
            id: 0,
        };
        assert_eq!(r.c.state(), State::Enabled);
        r
    }

    /// Send `command`, step until its ack; the ack and the cycles it took.
    fn ask(&mut self, command: Command) -> (Ack, u64) {
        self.id += 1;
        self.ch.queue(self.id, 1, 0, command).expect("queue");
        for n in 1..=1000 {
            self.step();
            if let Some(a) = self.ch.acks.pop() {
                return (a, n);
            }
        }
        panic!("no answer");
    }

    /// Disable, and let the spring settle (1.5 s).
    fn disable(&mut self) {
        self.ch.disable.request();
        while !self.c.drive_idle() {
            self.step();
        }
        for _ in 0..1500 {
            self.step();
        }
    }

    /// Mean measured force over `n` cycles.
    fn mean_force(&mut self, n: u32) -> f64 {
        (0..n).map(|_| self.step().force_n).sum::<f64>() / f64::from(n)
    }
}

/// At rest with the drive disabled: the mean measured force (N).
fn at_rest(error_n: f64) -> (Rig, f64) {
    let mut r = Rig::new(error_n, HumanMotion::Fixed);
    r.disable();
    let f = r.mean_force(200);
    (r, f)
}

#[test]
fn tare_takes_the_zero_at_rest_and_status_shows_it() {
    let mut r = Rig::new(3.0, HumanMotion::Fixed);
    let (a, _) = r.ask(Command::Tare);
    assert_eq!(
        a.result,
        Err(CommandError::Tare(TareRefusal::DriveEnabled)),
        "refused while enabled"
    );
    // At rest after the disable the spring reads its preload held by the screw's friction plus the pot's
    // own error: the tare takes both out.
    let (mut r, before) = at_rest(3.0);
    let (a, cycles) = r.ask(Command::Tare);
    assert!(a.result.is_ok(), "{a:?}");
    let after = r.mean_force(200);
    let (offset, zero_lsb) = r.ch.force_zero.get();
    println!(
        "tare: answered after {cycles} cycles; at rest {before:.3} N before, {after:.3} N after; zero in use {zero_lsb:.2} LSB ({offset:+.3} N)"
    );
    assert!(before.abs() > 1.0, "something to tare: {before}");
    assert!(
        after.abs() < 0.25,
        "tared (the spring still creeps a little): {after}"
    );
    assert!((offset - before).abs() < 0.25, "{offset} {before}");
    assert!(zero_lsb != 2048.0, "status shows the new zero: {zero_lsb}");
    assert!(cycles <= 201, "{cycles}");
    assert_eq!(r.c.force_zero_n(), offset);
    // Enables and runs on the new zero.
    let (a, _) = r.ask(Command::Enable);
    assert!(a.result.is_ok());
    r.step();
    assert_eq!(r.c.state(), State::Enabled);
}

#[test]
fn an_implausible_zero_is_refused_and_changes_nothing() {
    let mut r = Rig::new(60.0, HumanMotion::Fixed);
    r.disable();
    let (a, _) = r.ask(Command::Tare);
    println!("{}", a.result.expect_err("refused"));
    assert!(matches!(
        a.result,
        Err(CommandError::Tare(TareRefusal::Implausible { .. }))
    ));
    assert_eq!(r.ch.force_zero.get().0, 0.0);
}

#[test]
fn a_moving_joint_is_refused() {
    // The person starts moving the joint at 1.5 s.
    let mut r = Rig::new(
        0.0,
        HumanMotion::MoveBetween {
            q_a_rad: 0.0,
            q_b_rad: 0.4,
            dwell_s: 1.5,
            move_s: 0.4,
        },
    );
    r.ch.disable.request();
    while r.k < 1450 {
        r.step();
    }
    let (a, _) = r.ask(Command::Tare);
    println!("{}", a.result.expect_err("refused"));
    assert!(matches!(
        a.result,
        Err(CommandError::Tare(
            TareRefusal::JointMoving { .. } | TareRefusal::ForceMoving { .. }
        ))
    ));
    assert_eq!(r.ch.force_zero.get().0, 0.0);
}
