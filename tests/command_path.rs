//! The loop's command path, stepped by hand on the embedded simulator (ControlCycle over SimBus, the
//! simulator's clock): for arbitrary interleavings of requests from several clients, an acknowledged
//! disable is in effect at the next cycle boundary unless a later enable was acknowledged after it, and no
//! gain or setpoint outside its range is ever applied; the disable line and a lease's expiry measured in
//! cycles to zero torque and to a disabled drive.

use proptest::prelude::*;
use sead::rt::channels::{Ack, Applied, CommandError, Sample};
use sead::rt::command::{Command, Target};
use sead::rt::lease::{ClientId, Fallback, LOCAL, LeaseState};
use sead::rt::supervisor::State;
use sead::service::config::{GainKeys, Settings, apply_gains, keys_of};
use sead::service::simulated::sim_params;
use sead::sim::faults::FaultsConfig;
use sead_test_support::inproc::Stepped;

struct Rig {
    st: Stepped,
    s: Settings,
    next_id: u64,
}

sead_test_support::stepped_rig!(Rig, st);

impl Rig {
    fn new(s: Settings) -> Self {
        // The drive comes up and the configured sine runs (config/sim.toml enables on start).
        let r = Self {
            st: Stepped::up(&s, &sim_params(&s, 1, FaultsConfig::default())),
            s,
            next_id: 0,
        };
        assert_eq!(r.c.state(), State::Enabled);
        r
    }

    fn send(&mut self, client: ClientId, command: Command) -> u64 {
        self.next_id += 1;
        self.ch
            .queue(self.next_id, client, 1000 + client as u32, command)
            .expect("queue");
        self.next_id
    }

    fn acks(&self) -> Vec<Ack> {
        std::iter::from_fn(|| self.ch.acks.pop()).collect()
    }
}

#[derive(Clone, Debug)]
enum Op {
    Enable(ClientId),
    /// Through the disable line (as the socket sends every disable).
    Disable,
    Setpoint(ClientId, f64),
    Sine(ClientId, f64, f64),
    Retune(ClientId, Option<f64>, Option<f64>),
    Lease(ClientId, u32),
    /// A complete parameter set from the daemon itself (SIGHUP), not range-checked on its way.
    Replace(f64),
    Renew(ClientId),
    Gone(ClientId),
    /// Run this many cycles.
    Step(u8),
}

fn op() -> impl Strategy<Value = Op> {
    let client = 1u64..4;
    prop_oneof![
        client.clone().prop_map(Op::Enable),
        Just(Op::Disable),
        (client.clone(), -400.0f64..400.0).prop_map(|(c, f)| Op::Setpoint(c, f)),
        (client.clone(), -200.0f64..200.0, 0.01f64..50.0).prop_map(|(c, a, f)| Op::Sine(c, a, f)),
        (
            client.clone(),
            proptest::option::of(0.1f64..5000.0),
            proptest::option::of(1.0f64..1e6)
        )
            .prop_map(|(c, wc, wo)| Op::Retune(c, wc, wo)),
        (client.clone(), prop_oneof![Just(0u32), 10u32..400]).prop_map(|(c, ms)| Op::Lease(c, ms)),
        (1.0f64..1e5).prop_map(Op::Replace),
        client.clone().prop_map(Op::Renew),
        client.prop_map(Op::Gone),
        (1u8..40).prop_map(Op::Step),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn an_acknowledged_disable_holds_and_nothing_out_of_range_is_applied(
        ops in proptest::collection::vec(op(), 1..60)
    ) {
        let s = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
        let ranges = s.first().limits.gains;
        let max_f = s.first().limits.setpoint_force_n;
        let mut r = Rig::new(s);
        // Within one cycle: the latest disable asked for, and the enables queued after it.
        let mut disable_asked: Option<u64> = None;
        let mut later_enables: Vec<u64> = Vec::new();
        let mut batch_enables: Vec<u64> = Vec::new();
        let mut earlier_enables: Vec<u64> = Vec::new();
        for op in ops {
            let steps = match op {
                Op::Enable(c) => {
                    let id = r.send(c, Command::Enable);
                    batch_enables.push(id);
                    if disable_asked.is_some() {
                        later_enables.push(id);
                    }
                    0
                }
                Op::Disable => {
                    disable_asked = Some(r.ch.disable.request());
                    later_enables.clear();
                    earlier_enables.clone_from(&batch_enables);
                    0
                }
                Op::Setpoint(c, f) => {
                    // Straight to the loop, not through the socket's validation: the loop holds the line.
                    r.send(c, Command::Track(Target::Setpoint(f)));
                    0
                }
                Op::Sine(c, a, f) => {
                    r.send(c, Command::Track(Target::Sine { amplitude_n: a, frequency_hz: f, offset_n: 0.0 }));
                    0
                }
                Op::Retune(c, wc, wo) => {
                    r.send(c, Command::Retune(GainKeys { wc, wo, ..GainKeys::default() }));
                    0
                }
                Op::Lease(c, ms) => {
                    r.send(c, Command::Lease { ms: Some(ms) });
                    0
                }
                Op::Replace(wo) => {
                    let keys = GainKeys { wo: Some(wo), ..GainKeys::default() };
                    if let Ok(g) = apply_gains(*r.c.gains(), &keys, r.s.first().limits.torque_nm) {
                        r.send(LOCAL, Command::Gains(g));
                    }
                    0
                }
                Op::Renew(c) => {
                    r.ch.lease.renew.store(c, std::sync::atomic::Ordering::Release);
                    0
                }
                Op::Gone(c) => {
                    r.ch.lease.gone.store(c, std::sync::atomic::Ordering::Release);
                    0
                }
                Op::Step(n) => n,
            };
            for _ in 0..steps {
                let sample = r.step();
                let acks = r.acks();
                if let Some(seq) = disable_asked.take() {
                    // Acknowledged at this boundary...
                    prop_assert!(r.ch.disable.applied.load(std::sync::atomic::Ordering::Acquire) >= seq);
                    // ... and in effect in this very cycle, unless an enable queued after it was
                    // acknowledged after it.
                    let re_enabled = acks.iter().any(|a| later_enables.contains(&a.id) && a.result.is_ok());
                    if !re_enabled {
                        prop_assert_ne!(sample.state, State::Enabled, "{:?}", acks);
                        prop_assert_eq!(sample.cmd_nm, 0.0);
                    }
                    // An enable queued before the disable is never applied after it.
                    for a in acks.iter().filter(|a| earlier_enables.contains(&a.id)) {
                        prop_assert_eq!(a.result, Err(CommandError::SupersededByDisable));
                    }
                    later_enables.clear();
                }
                batch_enables.clear();
                earlier_enables.clear();
                for a in &acks {
                    if let Ok(Applied::Gains(g)) = a.result {
                        prop_assert!(ranges.check(&g).is_ok(), "applied out of range: {:?}", keys_of(&g));
                    }
                }
                prop_assert!(ranges.check(r.c.gains()).is_ok(), "running out of range: {:?}", keys_of(r.c.gains()));
                prop_assert!(sample.ref_n.abs() <= max_f + 1e-9, "reference {} beyond ±{max_f}", sample.ref_n);
                prop_assert!(sample.cmd_nm.abs() <= r.s.first().limits.torque_nm);
            }
        }
    }
}

/// Cycles stepped until `f` holds after one (0 = the first), at most `max`.
fn cycles_until(r: &mut Rig, max: u32, mut f: impl FnMut(&Rig, &Sample) -> bool) -> Option<u32> {
    for n in 0..max {
        let s = r.step();
        if f(r, &s) {
            return Some(n);
        }
    }
    None
}

#[test]
fn the_disable_line_zeroes_torque_in_the_next_cycle_and_disables_the_drive() {
    let mut r = Rig::new(Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml"));
    // A queue full of other requests does not hold it up.
    for _ in 0..60 {
        r.send(1, Command::Track(Target::Setpoint(10.0)));
    }
    let queued_enable = r.send(2, Command::Enable);
    let seq = r.ch.disable.request();
    let to_zero = cycles_until(&mut r, 1, |_, s| {
        s.cmd_nm == 0.0 && s.state == State::Disabled
    });
    assert_eq!(
        r.ch.disable
            .applied
            .load(std::sync::atomic::Ordering::Acquire),
        seq
    );
    let acks = r.acks();
    assert!(
        acks.iter()
            .any(|a| a.id == queued_enable && a.result == Err(CommandError::SupersededByDisable)),
        "the enable queued before the disable is refused: {acks:?}"
    );
    let to_off = cycles_until(&mut r, 500, |r, _| r.c.drive_idle()).map(|n| n + 1);
    println!(
        "disable line: zero torque after {to_zero:?} cycles (0 = the cycle at the next boundary), drive disabled after {to_off:?} cycles"
    );
    assert_eq!(to_zero, Some(0));
    assert!(to_off.is_some_and(|n| n <= 10), "{to_off:?}");
}

/// What a lease expiry did, in cycles on the simulator's clock.
#[derive(Debug)]
struct Expired {
    /// From the cycle that applied the holder's last command to the cycle the lease expired in.
    after_last_command: u64,
    /// From the expiry cycle to the first cycle with zero torque / in zero-force mode / drive disabled
    /// (0 = the expiry cycle itself).
    to_zero_torque: Option<u64>,
    to_zero_force_mode: Option<u64>,
    to_drive_off: Option<u64>,
    state: State,
    mode: &'static str,
}

fn lease_expiry(fallback: Fallback) -> Expired {
    let mut s = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
    s.socket.on_lease_expired = fallback;
    let mut r = Rig::new(s);
    let k0 = r.k;
    r.send(5, Command::Lease { ms: Some(200) });
    r.send(5, Command::Track(Target::Setpoint(20.0)));
    r.step();
    assert!(r.acks().iter().all(|a| a.result.is_ok()));
    // Another client is refused while the lease is held, and does not renew it.
    r.send(6, Command::Track(Target::Setpoint(-20.0)));
    r.step();
    let acks = r.acks();
    assert!(
        matches!(acks[0].result, Err(CommandError::Lease(_))),
        "{acks:?}"
    );
    let (mut expired, mut zero, mut zf, mut off) = (None, None, None, None);
    let mut last = None;
    for _ in 0..2000 {
        let k = r.k;
        let sample = r.step();
        if expired.is_none() && matches!(r.c.lease(), LeaseState::Expired { .. }) {
            expired = Some(k);
        }
        if let Some(e) = expired {
            if zero.is_none() && sample.cmd_nm == 0.0 {
                zero = Some(k - e);
            }
            if zf.is_none() && sample.mode.name() == "zero-force" {
                zf = Some(k - e);
            }
            if off.is_none() && r.c.drive_idle() {
                off = Some(k - e);
            }
            if k > e + 300 {
                last = Some(sample);
                break;
            }
        }
    }
    let e = expired.expect("the lease expires");
    Expired {
        after_last_command: e - k0,
        to_zero_torque: zero,
        to_zero_force_mode: zf,
        to_drive_off: off,
        state: r.c.state(),
        mode: last.expect("ran on").mode.name(),
    }
}

#[test]
fn a_silent_lease_holder_expires_into_its_fallback() {
    let d = lease_expiry(Fallback::Disable);
    println!("lease 200 ms, on_lease_expired = disable: {d:?}");
    assert_eq!(d.after_last_command, 200);
    assert_eq!(d.to_zero_torque, Some(0));
    assert!(d.to_drive_off.is_some_and(|n| n <= 10), "{d:?}");
    assert_eq!((d.state, d.mode), (State::Disabled, "zero-force"));

    let z = lease_expiry(Fallback::ZeroForce);
    println!("lease 200 ms, on_lease_expired = zero-force: {z:?}");
    assert_eq!(z.after_last_command, 200);
    assert_eq!(z.to_zero_force_mode, Some(0));
    assert_eq!(z.to_drive_off, None, "zero force keeps the drive enabled");
    assert_eq!((z.state, z.mode), (State::Enabled, "zero-force"));
}
