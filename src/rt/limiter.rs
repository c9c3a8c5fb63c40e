//! 1 kHz path. Setpoint limits, enforced not trusted: whatever the trajectory, the socket or a prefilter asks
//! for, the reference reaching the controller stays within ±force and changes at most rate·dt per cycle.

use crate::control::Reference;

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SetpointLimiter {
    max_force: f64,
    max_rate: f64,
    last: f64,
}

impl SetpointLimiter {
    /// `max_force` (N) and `max_rate` (N/s) come from validated settings (finite, > 0).
    pub fn new(max_force: f64, max_rate: f64) -> Self {
        Self {
            max_force,
            max_rate,
            last: 0.0,
        }
    }

    /// Restart from a force (N) without a rate step: on enable, so the first reference is the measured force.
    pub fn restart_at(&mut self, force_n: f64) {
        self.last = if force_n.is_finite() {
            force_n.clamp(-self.max_force, self.max_force)
        } else {
            0.0
        };
    }

    /// The reference it let through last (or restarted at): always within ±`max_force`.
    pub fn last(&self) -> f64 {
        self.last
    }

    /// Limit one reference sample for a period `dt` (s). When the limits bite, the derivatives handed on are
    /// those of the limited signal, so the feed-forward does not push past the limit.
    pub fn limit(&mut self, r: &Reference, dt: f64) -> Reference {
        let step = self.max_rate * dt;
        let wanted = if r.f.is_finite() { r.f } else { self.last };
        let f = wanted
            .clamp(-self.max_force, self.max_force)
            .clamp(self.last - step, self.last + step);
        let out = if f == r.f && r.df.is_finite() && r.ddf.is_finite() {
            Reference {
                f,
                df: r.df.clamp(-self.max_rate, self.max_rate),
                ddf: r.ddf,
            }
        } else {
            Reference {
                f,
                df: if dt > 0.0 { (f - self.last) / dt } else { 0.0 },
                ddf: 0.0,
            }
        };
        self.last = f;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const DT: f64 = 1e-3;

    #[test]
    fn passes_a_reference_within_limits_untouched() {
        let mut l = SetpointLimiter::new(100.0, 2000.0);
        let r = Reference {
            f: 0.5,
            df: 10.0,
            ddf: -3.0,
        };
        assert_eq!(l.limit(&r, DT), r);
    }

    #[test]
    fn a_step_becomes_a_ramp_and_stops_at_the_limit() {
        let mut l = SetpointLimiter::new(100.0, 2000.0);
        let step = Reference {
            f: 500.0,
            ..Reference::default()
        };
        let first = l.limit(&step, DT);
        assert!((first.f - 2.0).abs() < 1e-12);
        assert!((first.df - 2000.0).abs() < 1e-9);
        assert_eq!(first.ddf, 0.0);
        let mut last = first;
        for _ in 0..100 {
            last = l.limit(&step, DT);
        }
        assert_eq!(last.f, 100.0);
        assert_eq!(last.df, 0.0);
    }

    #[test]
    fn non_finite_holds_the_last_value() {
        let mut l = SetpointLimiter::new(100.0, 2000.0);
        l.restart_at(5.0);
        let out = l.limit(
            &Reference {
                f: f64::NAN,
                df: 1.0,
                ddf: 1.0,
            },
            DT,
        );
        assert_eq!(
            out,
            Reference {
                f: 5.0,
                df: 0.0,
                ddf: 0.0
            }
        );
        let out = l.limit(
            &Reference {
                f: 5.0,
                df: f64::INFINITY,
                ddf: 0.0,
            },
            DT,
        );
        assert_eq!(
            out,
            Reference {
                f: 5.0,
                df: 0.0,
                ddf: 0.0
            }
        );
        l.restart_at(f64::NAN);
        assert_eq!(l.limit(&Reference::default(), DT).f, 0.0);
    }

    proptest! {
        #[test]
        fn output_always_within_force_and_rate(
            max_force in 1.0f64..500.0,
            max_rate in 1.0f64..1e5,
            inputs in prop::collection::vec((-1e4f64..1e4, -1e6f64..1e6, -1e8f64..1e8), 1..200),
        ) {
            let mut l = SetpointLimiter::new(max_force, max_rate);
            let mut prev = 0.0;
            for (f, df, ddf) in inputs {
                let out = l.limit(&Reference { f, df, ddf }, DT);
                prop_assert!(out.f.abs() <= max_force);
                prop_assert!((out.f - prev).abs() <= max_rate * DT * (1.0 + 1e-9));
                prop_assert!(out.df.abs() <= max_rate * (1.0 + 1e-9));
                prop_assert!(out.ddf.is_finite());
                prev = out.f;
            }
        }
    }
}
