//! Reference generation: built-in trajectories with analytic F_d, F_d', F_d'', and a tracking differentiator
//! that turns a streamed setpoint into a smooth, rate-limited reference with its derivatives.

use super::Reference;
use super::params::{ControlConfigError, non_negative, positive};
use core::f64::consts::TAU;

/// Built-in force trajectories (N); all times in s, frequencies in Hz.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Trajectory {
    Constant {
        f: f64,
    },
    /// From `from` to `to` starting at `t0` over `rise` s with the quintic smoothstep (continuous F_d'').
    Step {
        from: f64,
        to: f64,
        t0: f64,
        rise: f64,
    },
    Sine {
        offset: f64,
        amplitude: f64,
        hz: f64,
    },
    /// Linear chirp from `f0_hz` to `f1_hz` over `duration` s, then a sine at `f1_hz`.
    Chirp {
        offset: f64,
        amplitude: f64,
        f0_hz: f64,
        f1_hz: f64,
        duration: f64,
    },
}

impl Trajectory {
    pub fn validate(self) -> Result<Self, ControlConfigError> {
        let finite = |field, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(ControlConfigError::Invalid {
                    field,
                    reason: "must be finite",
                })
            }
        };
        match self {
            Trajectory::Constant { f } => finite("f", f)?,
            Trajectory::Step { from, to, t0, rise } => {
                finite("from", from)?;
                finite("to", to)?;
                non_negative("t0", t0)?;
                positive("rise", rise)?;
            }
            Trajectory::Sine {
                offset,
                amplitude,
                hz,
            } => {
                finite("offset", offset)?;
                finite("amplitude", amplitude)?;
                non_negative("hz", hz)?;
            }
            Trajectory::Chirp {
                offset,
                amplitude,
                f0_hz,
                f1_hz,
                duration,
            } => {
                finite("offset", offset)?;
                finite("amplitude", amplitude)?;
                non_negative("f0_hz", f0_hz)?;
                non_negative("f1_hz", f1_hz)?;
                positive("duration", duration)?;
            }
        }
        Ok(self)
    }

    /// F_d and its first two derivatives at time `t` (s).
    pub fn eval(&self, t: f64) -> Reference {
        match *self {
            Trajectory::Constant { f } => Reference {
                f,
                df: 0.0,
                ddf: 0.0,
            },
            Trajectory::Step { from, to, t0, rise } => {
                let x = ((t - t0) / rise).clamp(0.0, 1.0);
                let inside = t > t0 && t < t0 + rise;
                let s = x * x * x * (10.0 + x * (-15.0 + 6.0 * x));
                let ds = 30.0 * x * x * (1.0 - x) * (1.0 - x);
                let dds = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x);
                let h = to - from;
                Reference {
                    f: from + h * s,
                    df: if inside { h * ds / rise } else { 0.0 },
                    ddf: if inside { h * dds / (rise * rise) } else { 0.0 },
                }
            }
            Trajectory::Sine {
                offset,
                amplitude,
                hz,
            } => {
                let w = TAU * hz;
                let (s, c) = (w * t).sin_cos();
                Reference {
                    f: offset + amplitude * s,
                    df: amplitude * w * c,
                    ddf: -amplitude * w * w * s,
                }
            }
            Trajectory::Chirp {
                offset,
                amplitude,
                f0_hz,
                f1_hz,
                duration,
            } => {
                let k = (f1_hz - f0_hz) / duration;
                let (phase, rate, accel) = if t <= duration {
                    (
                        TAU * (f0_hz * t + 0.5 * k * t * t),
                        TAU * (f0_hz + k * t),
                        TAU * k,
                    )
                } else {
                    let end = TAU * (f0_hz * duration + 0.5 * k * duration * duration);
                    (end + TAU * f1_hz * (t - duration), TAU * f1_hz, 0.0)
                };
                let (s, c) = phase.sin_cos();
                Reference {
                    f: offset + amplitude * s,
                    df: amplitude * c * rate,
                    ddf: amplitude * (c * accel - s * rate * rate),
                }
            }
        }
    }
}

/// Limits and bandwidth of the setpoint tracking differentiator.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PrefilterParams {
    /// Bandwidth ω (rad/s) of the critically damped 2nd-order prefilter r'' = ω²(s − r) − 2ω r'.
    pub bw: f64,
    /// |F_d'| ≤ this (N/s).
    pub rate_limit: f64,
    /// |F_d''| ≤ this (N/s²).
    pub accel_limit: f64,
}

impl Default for PrefilterParams {
    fn default() -> Self {
        PrefilterParams {
            bw: 30.0,
            rate_limit: 500.0,
            accel_limit: 2.0e4,
        }
    }
}

impl PrefilterParams {
    pub fn validate(self) -> Result<Self, ControlConfigError> {
        positive("bw", self.bw)?;
        positive("rate_limit", self.rate_limit)?;
        positive("accel_limit", self.accel_limit)?;
        Ok(self)
    }
}

/// A streamed setpoint through a rate- and acceleration-limited 2nd-order prefilter. Integrated with the
/// exact constant-acceleration step, so F_d' is the derivative of F_d that the controller sees.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SetpointFilter {
    params: PrefilterParams,
    setpoint: f64,
    r: f64,
    dr: f64,
    ddr: f64,
}

impl SetpointFilter {
    pub fn new(params: PrefilterParams, initial: f64) -> Result<Self, ControlConfigError> {
        let params = params.validate()?;
        if !initial.is_finite() {
            return Err(ControlConfigError::Invalid {
                field: "initial",
                reason: "must be finite",
            });
        }
        Ok(SetpointFilter {
            params,
            setpoint: initial,
            r: initial,
            dr: 0.0,
            ddr: 0.0,
        })
    }

    /// A new target; non-finite values are ignored (the last finite target stays).
    pub fn set(&mut self, setpoint: f64) {
        if setpoint.is_finite() {
            self.setpoint = setpoint;
        }
    }

    pub fn setpoint(&self) -> f64 {
        self.setpoint
    }

    /// Start at `f` at rest (bumpless mode changes).
    pub fn reset(&mut self, f: f64) {
        if f.is_finite() {
            self.r = f;
            self.setpoint = f;
            self.dr = 0.0;
            self.ddr = 0.0;
        }
    }

    pub fn current(&self) -> Reference {
        Reference {
            f: self.r,
            df: self.dr,
            ddf: self.ddr,
        }
    }

    /// Advance one period and return the reference at its end.
    pub fn step(&mut self, dt: f64) -> Reference {
        if !(dt.is_finite() && dt > 0.0) {
            return self.current();
        }
        let p = self.params;
        // Keep the discrete loop well inside its stability region for any dt.
        let w = p.bw.min(0.5 / dt);
        let mut acc = (w * w * (self.setpoint - self.r) - 2.0 * w * self.dr)
            .clamp(-p.accel_limit, p.accel_limit);
        let mut dr = self.dr + acc * dt;
        if dr.abs() > p.rate_limit {
            dr = dr.clamp(-p.rate_limit, p.rate_limit);
            acc = (dr - self.dr) / dt;
        }
        self.r += 0.5 * (self.dr + dr) * dt;
        self.dr = dr;
        self.ddr = acc;
        self.current()
    }
}
