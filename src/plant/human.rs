//! The human at the joint: an impedance (stiffness + damping, `HumanParams`) pulling the joint toward a
//! target trajectory, or nothing when the hand is off. `Fixed` is the paper's bench: the joint is clamped.

use super::params::{HumanParams, PlantError, finite, non_negative, positive};

/// What the human does with the joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HumanMotion {
    /// The joint is clamped at q = 0 (kinematically): the paper's force-tracking bench.
    Fixed,
    /// Nobody touches the joint.
    Free,
    /// Hold the joint at one angle.
    Hold { q_rad: f64 },
    /// Dwell at `q_a`, move smoothly to `q_b` in `move_s`, dwell, move back; repeat (zero-force control, fig 12).
    MoveBetween {
        q_a_rad: f64,
        q_b_rad: f64,
        dwell_s: f64,
        move_s: f64,
    },
    /// Grab the joint where it is, push it to `q_rad` in `push_s`, hold for `hold_s`, let go for
    /// `release_s`; repeat (impedance control, fig 13 / eq 64).
    PushRelease {
        q_rad: f64,
        push_s: f64,
        hold_s: f64,
        release_s: f64,
    },
}

impl HumanMotion {
    /// Checks the numbers of the motion; the error names the bad field.
    pub fn validate(&self) -> Result<(), PlantError> {
        match *self {
            Self::Fixed | Self::Free => Ok(()),
            Self::Hold { q_rad } => finite("human.q_rad", q_rad),
            Self::MoveBetween {
                q_a_rad,
                q_b_rad,
                dwell_s,
                move_s,
            } => {
                finite("human.q_a_rad", q_a_rad)?;
                finite("human.q_b_rad", q_b_rad)?;
                non_negative("human.dwell_s", dwell_s)?;
                positive("human.move_s", move_s)
            }
            Self::PushRelease {
                q_rad,
                push_s,
                hold_s,
                release_s,
            } => {
                finite("human.q_rad", q_rad)?;
                positive("human.push_s", push_s)?;
                non_negative("human.hold_s", hold_s)?;
                non_negative("human.release_s", release_s)
            }
        }
    }
}

/// The hand's target at one instant, or no hand.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Hand {
    Off,
    Track { q_rad: f64, dq_rad_s: f64 },
}

/// A motion in progress: when it started and, for `PushRelease`, where the current push grabbed the joint.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Human {
    motion: HumanMotion,
    t0_s: f64,
    cycle: u64,
    q_grab_rad: f64,
}

impl Human {
    pub(crate) fn new(motion: HumanMotion, t0_s: f64, q_rad: f64) -> Self {
        Self {
            motion,
            t0_s,
            cycle: 0,
            q_grab_rad: q_rad,
        }
    }

    pub(crate) fn motion(&self) -> HumanMotion {
        self.motion
    }

    pub(crate) fn is_fixed(&self) -> bool {
        matches!(self.motion, HumanMotion::Fixed)
    }

    /// Called at the start of every integrator sub-step: a new push cycle grabs the joint where it is now.
    pub(crate) fn begin_substep(&mut self, t_s: f64, q_rad: f64) {
        if let HumanMotion::PushRelease {
            push_s,
            hold_s,
            release_s,
            ..
        } = self.motion
        {
            let period = push_s + hold_s + release_s;
            let elapsed = t_s - self.t0_s;
            if period > 0.0 && elapsed >= 0.0 {
                // Saturating float-to-int cast; a plant runs far fewer than 2^64 cycles.
                let cycle = (elapsed / period).floor() as u64;
                if cycle != self.cycle {
                    self.cycle = cycle;
                    self.q_grab_rad = q_rad;
                }
            }
        }
    }

    /// Torque the human applies to the joint (Nm), positive in the direction of increasing q.
    pub(crate) fn torque_nm(&self, p: &HumanParams, t_s: f64, q_rad: f64, dq_rad_s: f64) -> f64 {
        match self.hand(t_s) {
            Hand::Off => 0.0,
            Hand::Track {
                q_rad: target,
                dq_rad_s: target_speed,
            } => {
                p.stiffness_nm_per_rad * (target - q_rad)
                    + p.damping_nm_s_per_rad * (target_speed - dq_rad_s)
            }
        }
    }

    fn hand(&self, t_s: f64) -> Hand {
        let elapsed = (t_s - self.t0_s).max(0.0);
        let hand = match self.motion {
            HumanMotion::Fixed | HumanMotion::Free => Hand::Off,
            HumanMotion::Hold { q_rad } => Hand::Track {
                q_rad,
                dq_rad_s: 0.0,
            },
            HumanMotion::MoveBetween {
                q_a_rad,
                q_b_rad,
                dwell_s,
                move_s,
            } => move_between(q_a_rad, q_b_rad, dwell_s, move_s, elapsed),
            HumanMotion::PushRelease {
                q_rad,
                push_s,
                hold_s,
                release_s,
            } => {
                let period = push_s + hold_s + release_s;
                // Time within the cycle `begin_substep` last saw; past its end (later RK4 stages of the last
                // sub-step of a cycle) the hand is still off, as in the release phase it ends with.
                let phase = elapsed - self.cycle as f64 * period;
                if !positive_finite(period) || phase >= push_s + hold_s {
                    Hand::Off
                } else if phase < push_s {
                    let (s, ds) = min_jerk(phase / push_s);
                    Hand::Track {
                        q_rad: self.q_grab_rad + (q_rad - self.q_grab_rad) * s,
                        dq_rad_s: (q_rad - self.q_grab_rad) * ds / push_s,
                    }
                } else {
                    Hand::Track {
                        q_rad,
                        dq_rad_s: 0.0,
                    }
                }
            }
        };
        match hand {
            // A motion with non-finite numbers (not validated) lets go rather than poison the state.
            Hand::Track { q_rad, dq_rad_s } if !(q_rad.is_finite() && dq_rad_s.is_finite()) => {
                Hand::Off
            }
            h => h,
        }
    }
}

fn move_between(q_a: f64, q_b: f64, dwell_s: f64, move_s: f64, elapsed: f64) -> Hand {
    let period = 2.0 * (dwell_s + move_s);
    if !positive_finite(period) || !positive_finite(move_s) {
        return Hand::Track {
            q_rad: q_a,
            dq_rad_s: 0.0,
        };
    }
    let phase = elapsed.rem_euclid(period);
    let half = dwell_s + move_s;
    let (from, to, phase) = if phase < half {
        (q_a, q_b, phase)
    } else {
        (q_b, q_a, phase - half)
    };
    if phase < dwell_s {
        Hand::Track {
            q_rad: from,
            dq_rad_s: 0.0,
        }
    } else {
        let (s, ds) = min_jerk((phase - dwell_s) / move_s);
        Hand::Track {
            q_rad: from + (to - from) * s,
            dq_rad_s: (to - from) * ds / move_s,
        }
    }
}

/// False for NaN, so a bad duration falls to the safe branch.
fn positive_finite(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// Minimum-jerk blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1] and ds/dτ: zero speed and acceleration at both ends.
fn min_jerk(tau: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let s = t * t * t * (10.0 + t * (-15.0 + 6.0 * t));
    let ds = 30.0 * t * t * (1.0 - t) * (1.0 - t);
    (s, ds)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target(h: &Human, t: f64) -> (f64, f64) {
        match h.hand(t) {
            Hand::Track { q_rad, dq_rad_s } => (q_rad, dq_rad_s),
            Hand::Off => panic!("expected the hand on at t = {t}"),
        }
    }

    #[test]
    fn min_jerk_goes_from_zero_to_one_with_still_ends() {
        assert_eq!(min_jerk(0.0), (0.0, 0.0));
        let (s1, ds1) = min_jerk(1.0);
        assert!((s1 - 1.0).abs() < 1e-15 && ds1.abs() < 1e-15);
        // The speed integrates to the distance (midpoint rule over 1000 slices).
        let area: f64 = (0..1000)
            .map(|k| min_jerk((k as f64 + 0.5) / 1000.0).1 / 1000.0)
            .sum();
        assert!((area - 1.0).abs() < 1e-6);
    }

    #[test]
    fn move_between_dwells_then_moves_and_comes_back() {
        let m = HumanMotion::MoveBetween {
            q_a_rad: -0.2,
            q_b_rad: 0.4,
            dwell_s: 1.0,
            move_s: 0.5,
        };
        let h = Human::new(m, 10.0, 0.0);
        assert_eq!(target(&h, 10.5), (-0.2, 0.0));
        let (q_mid, dq_mid) = target(&h, 11.25);
        assert!((q_mid - 0.1).abs() < 1e-12 && dq_mid > 0.0);
        assert_eq!(target(&h, 12.0), (0.4, 0.0));
        let (_, dq_back) = target(&h, 12.75);
        assert!(dq_back < 0.0);
        let (q_end, _) = target(&h, 13.0 - 1e-9);
        assert!((q_end + 0.2).abs() < 1e-9);
    }

    #[test]
    fn push_release_grabs_where_the_joint_is_and_lets_go() {
        let m = HumanMotion::PushRelease {
            q_rad: 0.5,
            push_s: 1.0,
            hold_s: 1.0,
            release_s: 2.0,
        };
        let mut h = Human::new(m, 0.0, 0.1);
        assert_eq!(target(&h, 0.0), (0.1, 0.0));
        assert_eq!(target(&h, 1.5), (0.5, 0.0));
        assert_eq!(h.hand(2.5), Hand::Off);
        // Next cycle: the joint is at -0.05 when the hand comes back.
        h.begin_substep(4.0, -0.05);
        assert_eq!(target(&h, 4.0), (-0.05, 0.0));
        assert_eq!(target(&h, 5.0), (0.5, 0.0));
        let p = HumanParams::default();
        assert_eq!(h.torque_nm(&p, 6.5, 0.3, 1.0), 0.0);
    }

    #[test]
    fn unvalidated_non_finite_motion_lets_go() {
        let h = Human::new(HumanMotion::Hold { q_rad: f64::NAN }, 0.0, 0.0);
        assert_eq!(h.torque_nm(&HumanParams::default(), 1.0, 0.0, 0.0), 0.0);
        assert!(HumanMotion::Hold { q_rad: f64::NAN }.validate().is_err());
        let bad = HumanMotion::MoveBetween {
            q_a_rad: 0.0,
            q_b_rad: 1.0,
            dwell_s: 1.0,
            move_s: 0.0,
        };
        assert!(matches!(
            bad.validate(),
            Err(PlantError::InvalidParam {
                field: "human.move_s",
                ..
            })
        ));
    }
}
