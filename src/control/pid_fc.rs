//! PID with friction compensation (63): u = kp·e + ki∫e + kd·ė + k_m·i_f(v), the force velocity v from a
//! band-limited derivative of the measured force, the friction current i_f from (62). The integrator stops
//! while the command is saturated in the direction it would grow (conditional integration).

use super::bumpless::{Bump, restart_point};
use super::filters::FilteredDerivative;
use super::params::{ControlConfigError, K_M_NM_PER_A, PidFcParams};
use super::{ControlFault, Estimates, ForceController, Reference, finite_inputs};

/// Conditional integration (shared with DOBC): add `increment` to `integral` unless the command
/// `without_i + integral` would then pass ±`lim` in the direction the error `e` pushes it.
pub(super) fn integrate_unless_saturated(
    integral: f64,
    increment: f64,
    without_i: f64,
    e: f64,
    lim: f64,
) -> f64 {
    let grown = integral + increment;
    let trial = without_i + grown;
    if (trial > lim && e > 0.0) || (trial < -lim && e < 0.0) {
        integral
    } else {
        grown
    }
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PidFc {
    params: PidFcParams,
    deriv: FilteredDerivative,
    integral_nm: f64,
    force: f64,
    u_prev: f64,
    bump: Bump,
}

impl PidFc {
    pub fn new(params: PidFcParams) -> Result<Self, ControlConfigError> {
        let params = params.validate()?;
        Ok(PidFc {
            params,
            deriv: FilteredDerivative::new(params.derivative_bw),
            integral_nm: 0.0,
            force: 0.0,
            u_prev: 0.0,
            bump: Bump::default(),
        })
    }

    pub fn params(&self) -> &PidFcParams {
        &self.params
    }

    pub fn retune(&mut self, params: PidFcParams) -> Result<(), ControlConfigError> {
        let params = params.validate()?;
        self.params = params;
        self.deriv.set_bandwidth(params.derivative_bw);
        self.bump.arm(self.u_prev);
        Ok(())
    }

    fn friction_nm(&self, v: f64) -> f64 {
        self.params
            .friction
            .map_or(0.0, |f| K_M_NM_PER_A * f.current_a(v))
    }
}

impl ForceController for PidFc {
    fn step(&mut self, force_n: f64, r: &Reference, dt: f64) -> Result<f64, ControlFault> {
        finite_inputs(force_n, r, dt)?;
        let p = self.params;
        let mut deriv = self.deriv;
        let v = deriv.step(force_n, dt);
        let e = r.f - force_n;
        let de = r.df - v;
        let lim = p.torque_limit_nm;
        let without_i = p.kp * e + p.kd * de + self.friction_nm(v);
        let integral =
            integrate_unless_saturated(self.integral_nm, p.ki * e * dt, without_i, e, lim);
        let mut bump = self.bump;
        let u = bump.apply(without_i + integral, dt).clamp(-lim, lim);
        if !(u.is_finite() && integral.is_finite()) {
            return Err(ControlFault::NonFinite("pid command"));
        }
        self.deriv = deriv;
        self.integral_nm = integral;
        self.bump = bump;
        self.force = force_n;
        self.u_prev = u;
        Ok(u)
    }

    fn reset_to(&mut self, force_n: f64, applied_u: f64) {
        let (f, u) = restart_point(force_n, applied_u);
        self.deriv.reset(f);
        // The integrator carries the held command (the friction term is zero at rest).
        self.integral_nm = u;
        self.force = f;
        self.u_prev = u;
        self.bump.arm(u);
    }

    fn estimates(&self) -> Estimates {
        Estimates {
            force: self.force,
            force_rate: self.deriv.value(),
            disturbance: 0.0,
            alpha: 0.0,
        }
    }
}
