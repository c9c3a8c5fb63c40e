use super::*;
use crate::io::can_actuators::CanActuators;
use crate::service::app::can_actuators;
use crate::service::config::Settings;
use crate::service::simulated::sim_params;
use crate::sim::SimBus;
use crate::sim::faults::{DropConfig, FaultsConfig};

const MS: u64 = 1_000_000;

/// A command from client 1, queued before any disable.
fn envelope(id: u64, command: Command) -> Envelope {
    Envelope {
        id,
        client: 1,
        pid: 0,
        disable_seq: 0,
        axis: crate::io::actuator::Axis::FIRST,
        command,
    }
}

fn settings() -> Settings {
    Settings::parse(include_str!("../../../config/sim.toml")).expect("sim.toml")
}

/// A clock that moves 50 µs per reading: a collect phase waiting for a frame that never comes ends after a
/// few readings, as it would in real time.
fn ticking() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static T: AtomicU64 = AtomicU64::new(0);
    T.fetch_add(50_000, Ordering::Relaxed)
}

type Cycle = ControlCycle<CanActuators<SimBus>>;

fn rig(faults: FaultsConfig) -> (Cycle, Channels) {
    let s = settings();
    let bus = SimBus::new(&sim_params(&s, 1, faults)).expect("sim");
    let io = can_actuators(bus, &s, ticking).expect("actuators");
    (ControlCycle::new(io, &s).expect("cycle"), Channels::new(64))
}

fn run(c: &mut Cycle, ch: &Channels, from: u64, n: u64) -> Vec<Sample> {
    (from..from + n)
        .map(|k| c.step(k * MS, false, ch))
        .collect()
}

fn rmse(samples: &[Sample]) -> f64 {
    let sq: f64 = samples.iter().map(|s| (s.ref_n - s.force_n).powi(2)).sum();
    (sq / samples.len() as f64).sqrt()
}

#[test]
fn starts_the_drive_and_tracks_the_configured_sine() {
    let (mut c, ch) = rig(FaultsConfig::default());
    let samples = run(&mut c, &ch, 0, 6000);
    assert_eq!(c.state(), State::Enabled);
    let tail = &samples[2000..];
    assert!(tail.iter().all(|s| s.state == State::Enabled));
    let peak = tail.iter().map(|s| s.ref_n.abs()).fold(0.0, f64::max);
    assert!(
        peak > 19.0,
        "the reference is the configured 20 N sine, peak {peak}"
    );
    let e = rmse(tail);
    // Within 20 % of the amplitude (the paper's hardware: 3.05 N RMSE for EESO-MFFC).
    assert!(e < 4.0, "RMSE {e} N");
    assert!(tail.iter().all(|s| s.cmd_nm.abs() <= 0.15));
}

#[test]
fn losing_the_sensor_stream_zeroes_torque_within_the_stale_budget() {
    let faults = FaultsConfig {
        drop_sensor: Some(DropConfig {
            from_s: 3.0,
            to_s: None,
            every: 1,
        }),
        ..FaultsConfig::default()
    };
    let (mut c, ch) = rig(faults);
    let samples = run(&mut c, &ch, 0, 3100);
    let first_missing = samples
        .iter()
        .position(|s| !s.sensor_fresh && s.cycle > 100)
        .expect("a gap");
    assert!(
        samples[first_missing - 100..first_missing]
            .iter()
            .all(|s| s.state == State::Enabled)
    );
    let first_zero = samples
        .iter()
        .position(|s| s.state != State::Enabled && s.cycle > 100)
        .expect("fault");
    let s = &samples[first_zero];
    assert_eq!(s.state.fault(), Some(Fault::SensorStale));
    assert_eq!(s.cmd_nm, 0.0);
    // Zero torque on the second cycle without a sensor frame.
    assert_eq!(
        first_zero,
        first_missing + 1,
        "fault at cycle {first_zero}, stream lost at {first_missing}"
    );
    assert!(samples[first_zero..].iter().all(|s| s.cmd_nm == 0.0));
}

#[test]
fn frame_to_command_uses_the_receive_stamps_when_asked() {
    // The loop's own clock moves 50 µs per reading: from read to command is well under a second.
    let (mut c, ch) = rig(FaultsConfig::default());
    run(&mut c, &ch, 0, 500);
    let f2c = &ch.status.frame_to_command;
    assert!(f2c.count() > 0);
    assert!(
        f2c.quantile_ns(1.0) < 1_000_000_000,
        "{:?}",
        f2c.percentiles()
    );

    // SimBus stamps frames with its simulated time (under 0.5 s here); a stamp clock reading 2^39 ns makes
    // every latency taken from the stamps larger than 2^39 − 0.5 s.
    let (mut c, ch) = rig(FaultsConfig::default());
    c.io_mut().measure_from_kernel_timestamps(|| 1 << 39);
    run(&mut c, &ch, 0, 500);
    let f2c = &ch.status.frame_to_command;
    assert!(f2c.count() > 0);
    assert!(
        f2c.quantile_ns(0.0) > (1 << 39) - 500_000_000,
        "{:?}",
        f2c.percentiles()
    );
}

#[test]
fn commands_apply_at_the_cycle_boundary_and_are_acknowledged() {
    let (mut c, ch) = rig(FaultsConfig::default());
    run(&mut c, &ch, 0, 500);
    let send = |id, command| ch.commands.push(envelope(id, command)).expect("queue");
    send(1, Command::Track(Target::Setpoint(30.0)));
    let samples = run(&mut c, &ch, 500, 2500);
    assert_eq!(
        ch.acks.pop().map(|a| (a.id, a.result)),
        Some((1, Ok(Applied::Done)))
    );
    let last = samples.last().expect("samples");
    assert!(
        (last.ref_n - 30.0).abs() < 1e-6 && (last.force_n - 30.0).abs() < 1.5,
        "{last:?}"
    );
    // The reference never steps: the prefilter and the limiter bound its rate.
    let max_step = samples
        .windows(2)
        .map(|w| (w[1].ref_n - w[0].ref_n).abs())
        .fold(0.0, f64::max);
    assert!(max_step <= 2000.0 * 1e-3 + 1e-9, "step {max_step} N");

    send(2, Command::Reset);
    run(&mut c, &ch, 3000, 1);
    assert_eq!(
        ch.acks.pop().map(|a| (a.id, a.result)),
        Some((2, Err(Refusal::NotFaulted.into())))
    );

    send(3, Command::Disable);
    let samples = run(&mut c, &ch, 3001, 50);
    assert_eq!(
        ch.acks.pop().map(|a| (a.id, a.result)),
        Some((3, Ok(Applied::Done)))
    );
    assert!(
        samples
            .iter()
            .all(|s| s.cmd_nm == 0.0 && s.state == State::Disabled)
    );
    assert!(c.drive_idle());
}

#[test]
fn a_drive_fault_latches_and_resets_once_cleared() {
    use crate::sim::faults::DriveFaultConfig;
    let faults = FaultsConfig {
        drive_fault: Some(DriveFaultConfig {
            at_s: 1.0,
            code: 0x2310,
            duration_s: Some(0.1),
        }),
        ..FaultsConfig::default()
    };
    let (mut c, ch) = rig(faults);
    let samples = run(&mut c, &ch, 0, 1500);
    assert_eq!(c.state().fault(), Some(Fault::DriveFault));
    assert!(samples[1010..].iter().all(|s| s.cmd_nm == 0.0));
    ch.commands
        .push(envelope(9, Command::Reset))
        .expect("queue");
    run(&mut c, &ch, 1500, 300);
    assert_eq!(
        ch.acks.pop().map(|a| (a.id, a.result)),
        Some((9, Ok(Applied::Done)))
    );
    assert_eq!(c.state(), State::Disabled);
    ch.commands
        .push(envelope(10, Command::Enable))
        .expect("queue");
    let samples = run(&mut c, &ch, 1800, 1000);
    assert_eq!(
        ch.acks.pop().map(|a| (a.id, a.result)),
        Some((10, Ok(Applied::Done)))
    );
    assert_eq!(samples.last().map(|s| s.state), Some(State::Enabled));
}

/// A snapshot taken mid-run through the slot, carried through CBOR and restored into a loop over the
/// recorded inputs: the restored loop continues bit for bit (commands, references, states), through a
/// gain change, a mode change, a sensor-stale fault, its reset and an enable.
#[test]
fn a_restored_snapshot_continues_bit_identical() {
    use crate::control::ModeKind;
    use crate::service::config::GainKeys;
    use crate::service::mcap_messages::InputsMessage;
    use crate::service::replay::ReplayIo;
    let faults = FaultsConfig {
        drop_sensor: Some(DropConfig {
            // 10 frames: `sensor-stale`, fewer than `sensor-frames-lost` counts.
            from_s: 2.2,
            to_s: Some(2.21),
            every: 1,
        }),
        ..FaultsConfig::default()
    };
    let (mut a, ch) = rig(faults);
    run(&mut a, &ch, 0, 1500);
    ch.snapshot.request();
    assert!(ch.snapshot.take().is_none(), "not before the boundary");
    let script = |k: u64| match k {
        1600 => Some(Command::Retune(GainKeys {
            wc: Some(14.0),
            ..GainKeys::default()
        })),
        1800 => Some(Command::Mode {
            mode: ModeKind::ZeroForce,
            stiffness_nm_per_rad: 0.0,
        }),
        1900 => Some(Command::Mode {
            mode: ModeKind::Tracking,
            stiffness_nm_per_rad: 0.0,
        }),
        2400 => Some(Command::Reset),
        2700 => Some(Command::Enable),
        _ => None,
    };
    let mut recorded = Vec::new();
    let mut snap = None;
    for k in 1500..3200 {
        if let Some(c) = script(k) {
            ch.commands.push(envelope(k, c)).expect("queue");
        }
        recorded.push(a.step(k * MS, false, &ch));
        while ch.acks.pop().is_some() {}
        if k == 1500 {
            snap = ch.snapshot.take();
        }
    }
    let snap = snap.expect("the loop wrote the snapshot at its boundary");
    assert_eq!(snap.cycle, 1500);
    assert!(
        recorded.iter().any(|s| s.state.fault().is_some()),
        "a fault"
    );
    assert_eq!(recorded.last().map(|s| s.state), Some(State::Enabled));
    let mut bytes = Vec::new();
    ciborium::into_writer(&snap, &mut bytes).expect("cbor");
    let snap: crate::rt::snapshot::LoopSnapshot = ciborium::from_reader(&bytes[..]).expect("cbor");

    let s = settings();
    let mut b = ControlCycle::new(ReplayIo::new(snap.feedback()), &s).expect("cycle");
    b.restore(&snap).expect("restore");
    let mut again = crate::rt::snapshot::LoopSnapshot::EMPTY;
    b.snapshot_into(&mut again);
    assert_eq!(again, snap, "restore takes every field of the snapshot");
    let chb = Channels::new(4);
    for r in &recorded {
        let k = r.cycle;
        if let Some(c) = script(k) {
            chb.commands.push(envelope(k, c)).expect("queue");
        }
        let mut staged = [None; MAX_AXES];
        staged[0] = Some(InputsMessage::of(r));
        b.io_mut().stage(&staged);
        let s = b.step(r.inputs.t_ns, r.inputs.overrun, &chb);
        while chb.acks.pop().is_some() {}
        assert_eq!(s.cycle, k);
        assert_eq!(
            (s.cmd_nm.to_bits(), s.ref_n.to_bits(), s.state, s.mode),
            (r.cmd_nm.to_bits(), r.ref_n.to_bits(), r.state, r.mode),
            "cycle {k}"
        );
    }
}

#[test]
fn every_sample_carries_the_laws_force_rate_estimate() {
    let (mut c, ch) = rig(FaultsConfig::default());
    let mut samples = Vec::new();
    for k in 0..4000 {
        let s = c.step(k * MS, false, &ch);
        // The running law's own F̂', bit for bit (not the force, not d̂).
        let own = c.axes[0].estimates().force_rate;
        assert_eq!(s.force_rate_hat.to_bits(), own.to_bits(), "cycle {k}");
        samples.push(s);
    }
    // And it is the measured force's rate: over each 0.1 s of the 20 N, 0.5 Hz sine, F̂' integrates to the
    // change of the force.
    let mut checked = 0;
    for w in samples[2000..].chunks(100) {
        let rise: f64 = w[1..].iter().map(|s| s.force_rate_hat * 1e-3).sum();
        let change = w[w.len() - 1].force_n - w[0].force_n;
        if change.abs() > 2.0 {
            checked += 1;
            assert!(
                (rise - change).abs() < 0.2 * change.abs() + 0.3,
                "∫F̂' dt {rise:.3} N vs ΔF {change:.3} N"
            );
        }
    }
    assert!(checked >= 8, "{checked} windows with the force moving");
}

#[test]
fn the_status_block_shows_the_gains_the_loop_runs() {
    use crate::service::config::GainKeys;
    let (mut c, ch) = rig(FaultsConfig::default());
    let gains = || {
        ch.status
            .axis_snapshot(Axis::FIRST)
            .gains
            .map(|(law, keys)| {
                assert_eq!(law.name(), "eeso-mffc", "config/sim.toml's law");
                keys
            })
    };
    assert_eq!(gains(), None, "nothing before the first cycle");
    run(&mut c, &ch, 0, 1);
    let configured = GainKeys {
        wc: Some(10.0),
        wo: Some(200.0),
        alpha0: Some(1e6),
        ..GainKeys::default()
    };
    assert_eq!(gains(), Some(configured), "config/sim.toml's [controller]");
    let send = |id, command| ch.commands.push(envelope(id, command)).expect("queue");
    send(
        1,
        Command::Retune(GainKeys {
            wc: Some(14.0),
            ..GainKeys::default()
        }),
    );
    run(&mut c, &ch, 1, 1);
    assert!(matches!(
        ch.acks.pop().map(|a| a.result),
        Some(Ok(Applied::Gains(_)))
    ));
    let retuned = GainKeys {
        wc: Some(14.0),
        ..configured
    };
    assert_eq!(gains(), Some(retuned));
    // Refused (outside [limits] wo_max): unchanged.
    send(
        2,
        Command::Retune(GainKeys {
            wo: Some(100_000.0),
            ..GainKeys::default()
        }),
    );
    run(&mut c, &ch, 2, 1);
    assert!(matches!(ch.acks.pop().map(|a| a.result), Some(Err(_))));
    assert_eq!(gains(), Some(retuned));
    // A whole parameter set (SIGHUP's way).
    let mut g = *c.axes[0].gains();
    if let Gains::Eeso(p) = &mut g {
        p.wo = 150.0;
    }
    send(3, Command::Gains(g));
    run(&mut c, &ch, 3, 1);
    assert!(matches!(
        ch.acks.pop().map(|a| a.result),
        Some(Ok(Applied::Gains(_)))
    ));
    assert_eq!(
        gains(),
        Some(GainKeys {
            wo: Some(150.0),
            ..retuned
        })
    );
}

#[test]
fn the_boundary_writes_the_fallback_mode_before_the_expired_lease() {
    use crate::rt::lease::LeaseState;
    let (mut c, ch) = rig(FaultsConfig::default());
    run(&mut c, &ch, 0, 100);
    ch.commands
        .push(envelope(1, Command::Lease { ms: Some(20) }))
        .expect("queue");
    run(&mut c, &ch, 100, 1);
    assert!(matches!(ch.lease.snapshot().state, LeaseState::Held { .. }));
    // No sample is published to the status block here (the runner does that after each cycle): what it
    // shows is only what the boundaries wrote.
    assert_eq!(ch.status.snapshot().mode, ModeKind::Tracking);
    let mut k = 101;
    while !matches!(ch.lease.snapshot().state, LeaseState::Expired { .. }) {
        assert!(k < 200, "the 20 ms lease never expired");
        run(&mut c, &ch, k, 1);
        k += 1;
    }
    assert_eq!(
        ch.status.snapshot().mode,
        ModeKind::ZeroForce,
        "the boundary that expired the lease wrote the fallback mode with it"
    );
    assert_eq!(
        ch.status
            .axis_snapshot(crate::io::actuator::Axis::FIRST)
            .mode,
        ModeKind::ZeroForce
    );
}
