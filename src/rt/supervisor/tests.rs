use super::*;
use crate::service::config::Settings;

fn params() -> SupervisorParams {
    let s = Settings::parse(include_str!("../../../config/sim.toml")).expect("sim.toml");
    SupervisorParams::new(&s.first().into(), &s.cycle)
}

/// A healthy cycle; `n` varies the raw reading so the stuck check stays quiet.
fn ok(n: u32) -> Observation {
    Observation {
        sensor: Some(SensorReading {
            fingerprint: u64::from(2000 + n % 7),
            force_n: 10.0,
            deflection_m: 10.0 / 24000.0,
        }),
        ..Observation::default()
    }
}

fn enabled() -> Supervisor {
    let mut s = Supervisor::new(params());
    assert_eq!(
        s.observe(&ok(0)),
        Verdict {
            torque: false,
            drive_enabled: false
        }
    );
    s.enable().expect("enable");
    assert_eq!(
        s.observe(&ok(1)),
        Verdict {
            torque: true,
            drive_enabled: true
        }
    );
    s
}

const ZERO_THEN_ON: Verdict = Verdict {
    torque: false,
    drive_enabled: true,
};
const OFF: Verdict = Verdict {
    torque: false,
    drive_enabled: false,
};

/// Feeds `bad` once: zero torque at once with the drive still on, then the drive off; latched.
fn trips(bad: Observation, cause: Fault) -> Supervisor {
    let mut s = enabled();
    assert_eq!(s.observe(&bad), ZERO_THEN_ON, "{cause:?}");
    assert_eq!(
        s.state(),
        State::Fault {
            cause,
            drive_off: false
        }
    );
    assert_eq!(s.observe(&ok(2)), OFF);
    assert_eq!(
        s.state(),
        State::Fault {
            cause,
            drive_off: true
        }
    );
    assert_eq!(s.enable(), Err(Refusal::Faulted(cause)));
    s
}

fn with_sensor(force_n: f64, deflection_m: f64) -> Observation {
    Observation {
        sensor: Some(SensorReading {
            fingerprint: 1,
            force_n,
            deflection_m,
        }),
        ..ok(3)
    }
}

#[test]
fn healthy_cycles_keep_torque_on() {
    let mut s = enabled();
    for n in 0..10_000 {
        assert_eq!(
            s.observe(&ok(n)),
            Verdict {
                torque: true,
                drive_enabled: true
            }
        );
    }
}

#[test]
fn stale_sensor_after_the_configured_cycles() {
    let p = params();
    let mut s = enabled();
    let missing = Observation {
        sensor: None,
        ..ok(0)
    };
    for _ in 1..p.stale_cycles {
        assert!(s.observe(&missing).torque, "tolerated gap");
    }
    assert_eq!(s.observe(&missing), ZERO_THEN_ON);
    assert_eq!(s.state().fault(), Some(Fault::SensorStale));
}

#[test]
fn stuck_sensor() {
    let p = params();
    let mut s = enabled();
    let same = with_sensor(10.0, 0.0);
    for _ in 0..p.stuck_cycles {
        assert!(s.observe(&same).torque);
    }
    assert!(!s.observe(&same).torque);
    assert_eq!(s.state().fault(), Some(Fault::SensorStuck));
}

#[test]
fn out_of_range_and_non_finite_sensor() {
    trips(with_sensor(p_range() + 1.0, 0.0), Fault::SensorOutOfRange);
    trips(with_sensor(f64::NAN, 0.0), Fault::SensorOutOfRange);
    trips(with_sensor(0.0, f64::INFINITY), Fault::SensorOutOfRange);
    let rejected = Observation {
        sensor: None,
        sensor_implausible: true,
        ..ok(1)
    };
    trips(rejected, Fault::SensorOutOfRange);
}

fn p_range() -> f64 {
    params().force_range_n
}

#[test]
fn force_and_deflection_over_limit() {
    let l = params().limits;
    trips(with_sensor(-(l.force_n + 0.1), 0.0), Fault::ForceOverLimit);
    trips(
        with_sensor(0.0, l.deflection_m * 1.01),
        Fault::DeflectionOverLimit,
    );
}

#[test]
fn drive_fault_bus_error_and_heartbeat() {
    trips(
        Observation {
            drive_fault: true,
            ..ok(1)
        },
        Fault::DriveFault,
    );
    trips(
        Observation {
            link_error: true,
            ..ok(1)
        },
        Fault::LinkError,
    );
    trips(
        Observation {
            link_lost: true,
            ..ok(1)
        },
        Fault::LinkLost,
    );
}

#[test]
fn controller_fault_zeroes_the_same_cycle() {
    let mut s = enabled();
    assert!(s.observe(&ok(1)).torque);
    assert_eq!(s.report(Fault::Controller), ZERO_THEN_ON);
    assert_eq!(s.observe(&ok(2)), OFF);
    // The cause is gone at the next clean cycle: reset works.
    assert_eq!(s.reset(), Ok(()));
    assert_eq!(s.state(), State::Disabled);
}

#[test]
fn overrun_budget() {
    let p = params();
    let mut s = enabled();
    let late = Observation {
        overrun: true,
        ..ok(1)
    };
    for _ in 1..p.overrun_cycles {
        assert!(s.observe(&late).torque);
    }
    assert!(s.observe(&ok(2)).torque, "a clean cycle restarts the count");
    for _ in 1..p.overrun_cycles {
        assert!(s.observe(&late).torque);
    }
    assert!(!s.observe(&late).torque);
    assert_eq!(s.state().fault(), Some(Fault::Overrun));
}

#[test]
fn reset_only_once_the_cause_is_gone() {
    let l = params().limits;
    let mut s = trips(with_sensor(l.force_n * 1.1, 0.0), Fault::ForceOverLimit);
    s.observe(&with_sensor(l.force_n * 1.1, 0.0));
    assert_eq!(s.reset(), Err(Refusal::CauseActive(Fault::ForceOverLimit)));
    s.observe(&ok(5));
    assert_eq!(s.reset(), Ok(()));
    assert_eq!(s.reset(), Err(Refusal::NotFaulted));
    assert_eq!(s.observe(&ok(6)), OFF, "reset leaves the drive disabled");
    s.enable().expect("enable after reset");
    assert!(s.observe(&ok(7)).torque);
}

#[test]
fn faults_latch_while_disabled_and_disable_is_immediate() {
    let mut s = Supervisor::new(params());
    assert_eq!(
        s.observe(&Observation {
            drive_fault: true,
            ..ok(0)
        }),
        OFF
    );
    assert_eq!(
        s.state(),
        State::Fault {
            cause: Fault::DriveFault,
            drive_off: true
        }
    );
    assert_eq!(s.enable(), Err(Refusal::Faulted(Fault::DriveFault)));
    let mut s = enabled();
    s.disable();
    assert_eq!(s.observe(&ok(2)), OFF);
    assert_eq!(s.state(), State::Disabled);
}

#[test]
fn fault_names_are_distinct() {
    let all = Fault::ALL;
    for (i, a) in all.iter().enumerate() {
        for b in &all[i + 1..] {
            assert_ne!(a.name(), b.name());
        }
    }
}

#[test]
fn joint_beyond_its_range_or_too_fast_trips_and_resets_only_back_inside() {
    let mut p = params();
    p.limits.joint = Some(crate::service::config::JointRange {
        min_rad: -1.0,
        max_rad: 1.0,
        margin_rad: 0.1,
        wall_nm_per_rad: 2.0,
    });
    p.limits.joint_speed_rad_s = Some(3.0);
    let at = |n: u32, q: f64, dq: f64| Observation {
        joint: Some(JointReading {
            angle_rad: q,
            speed_rad_s: dq,
        }),
        ..ok(n)
    };
    let mut s = Supervisor::new(p);
    s.observe(&ok(0));
    s.enable().expect("enable");
    assert!(
        s.observe(&at(1, 1.05, 0.0)).torque,
        "inside the margin: the wall, no fault"
    );
    let v = s.observe(&at(2, 1.11, 0.0));
    assert!(!v.torque);
    assert_eq!(s.state().fault(), Some(Fault::JointOutOfRange));
    s.observe(&at(3, 1.05, 0.0));
    assert_eq!(
        s.reset(),
        Err(Refusal::CauseActive(Fault::JointOutOfRange)),
        "within the margin is not back inside"
    );
    s.observe(&at(4, 0.9, 0.0));
    s.reset().expect("back inside");
    s.enable().expect("enable");
    s.observe(&at(5, 0.0, -3.5));
    assert_eq!(s.state().fault(), Some(Fault::JointOverspeed));
    s.observe(&at(6, 0.0, f64::NAN));
    assert!(
        s.reset().is_err(),
        "a NaN speed is no speed below the limit"
    );
    s.observe(&at(7, 0.0, 1.0));
    s.reset().expect("slow again");
}

#[test]
fn named_drive_faults_and_a_sensor_restart_trip_under_their_own_names() {
    for cause in [
        Fault::DriveReboot,
        Fault::DriveNotOperational,
        Fault::DriveQuickStop,
        Fault::DriveSto,
        Fault::DriveLeftOperation,
        Fault::DriveStatusUndefined,
        Fault::DriveFeedbackMissing,
    ] {
        trips(
            Observation {
                drive_fault: true,
                drive_cause: Some(cause),
                ..ok(3)
            },
            cause,
        );
    }
    // A drive fault without a more precise name stays `drive-fault`.
    trips(
        Observation {
            drive_fault: true,
            ..ok(3)
        },
        Fault::DriveFault,
    );
    trips(
        Observation {
            sensor_restarted: true,
            ..ok(3)
        },
        Fault::SensorReboot,
    );
}

#[test]
fn lost_samples_are_a_fault_only_beyond_the_windows_allowance() {
    let p = params();
    assert!(p.lost_window_cycles > 10 && p.lost_max > 0);
    let lossy = |n: u32, lost: u16| Observation {
        sensor_lost: lost,
        ..ok(n)
    };
    // Exactly the allowance, spread over the window: no fault.
    let mut s = enabled();
    for n in 0..p.lost_max {
        assert!(s.observe(&lossy(n, 1)).torque, "cycle {n}");
    }
    // The window ends: its count starts over.
    for n in p.lost_max..p.lost_window_cycles + 1 {
        assert!(s.observe(&ok(n)).torque);
    }
    for n in 0..p.lost_max {
        assert!(s.observe(&lossy(n, 1)).torque, "second window, cycle {n}");
    }
    // One more within the same window: the fault.
    assert_eq!(s.observe(&lossy(0, 1)), ZERO_THEN_ON);
    assert_eq!(s.state().fault(), Some(Fault::SensorFramesLost));
}

#[test]
fn a_peer_trip_is_zero_torque_now_drive_off_next_and_resets_without_a_cause() {
    let mut s = Supervisor::new(params());
    s.enable().expect("enable");
    assert!(s.observe(&ok(1)).torque);
    let v = s.trip_by_peer();
    assert_eq!(
        (v.torque, v.drive_enabled),
        (false, true),
        "zero torque this cycle"
    );
    let v = s.observe(&ok(2));
    assert_eq!(
        (v.torque, v.drive_enabled),
        (false, false),
        "drive off next"
    );
    assert_eq!(s.state().fault(), Some(Fault::PeerFault));
    s.reset().expect("no cause of its own");
    assert_eq!(s.state(), State::Disabled);
}
