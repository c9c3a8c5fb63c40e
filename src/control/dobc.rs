//! Disturbance-observer-based control (fig 9). An outer PID acts on the force error (conditional
//! integration); the DOB estimates the
//! input-equivalent disturbance d̂_u = Q·P_n⁻¹·F − Q·u with the nominal model (61) and the 2nd-order low-pass
//! Q(s) = ωq² / (s² + 2ζωq s + ωq²), which makes Q·P_n⁻¹ proper. Both filters are Tustin biquads; Q·u uses the
//! command applied in the previous period (the limited one), which also breaks the algebraic loop.

use super::bumpless::{Bump, restart_point};
use super::filters::{Biquad, FilteredDerivative};
use super::params::{ControlConfigError, DobcParams};
use super::pid_fc::integrate_unless_saturated;
use super::{ControlFault, Estimates, ForceController, Reference, finite_inputs};

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dobc {
    params: DobcParams,
    deriv: FilteredDerivative,
    q_pinv: Biquad,
    q_u: Biquad,
    d_hat: f64,
    integral_nm: f64,
    force: f64,
    u_prev: f64,
    /// The DOB filters start settled on the next sample (first step, after a reset or a new model).
    settle: bool,
    bump: Bump,
}

fn filters(p: &DobcParams) -> (Biquad, Biquad) {
    let wq2 = p.q_bw * p.q_bw;
    let den = [2.0 * p.q_damping * p.q_bw, wq2];
    let m = p.model;
    let g = wq2 / m.b;
    (
        Biquad::new([g, g * m.a1, g * m.a2], den),
        Biquad::new([0.0, 0.0, wq2], den),
    )
}

impl Dobc {
    pub fn new(params: DobcParams) -> Result<Self, ControlConfigError> {
        let params = params.validate()?;
        let (q_pinv, q_u) = filters(&params);
        Ok(Dobc {
            params,
            deriv: FilteredDerivative::new(params.derivative_bw),
            q_pinv,
            q_u,
            d_hat: 0.0,
            integral_nm: 0.0,
            force: 0.0,
            u_prev: 0.0,
            settle: true,
            bump: Bump::default(),
        })
    }

    pub fn params(&self) -> &DobcParams {
        &self.params
    }

    /// New gains at run time; a changed model or Q restarts the DOB filters from the last force and command.
    pub fn retune(&mut self, params: DobcParams) -> Result<(), ControlConfigError> {
        let params = params.validate()?;
        let refilter = params.model != self.params.model
            || params.q_bw != self.params.q_bw
            || params.q_damping != self.params.q_damping;
        self.params = params;
        self.deriv.set_bandwidth(params.derivative_bw);
        if refilter {
            let (q_pinv, q_u) = filters(&params);
            self.q_pinv = q_pinv;
            self.q_u = q_u;
            self.settle = true;
        }
        self.bump.arm(self.u_prev);
        Ok(())
    }
}

impl ForceController for Dobc {
    fn step(&mut self, force_n: f64, r: &Reference, dt: f64) -> Result<f64, ControlFault> {
        finite_inputs(force_n, r, dt)?;
        let p = self.params;
        let (mut q_pinv, mut q_u, mut deriv) = (self.q_pinv, self.q_u, self.deriv);
        if self.settle {
            q_pinv.settle(force_n, dt);
            q_u.settle(self.u_prev, dt);
            deriv.reset(force_n);
        }
        let v = deriv.step(force_n, dt);
        let d_hat = q_pinv.step(force_n, dt) - q_u.step(self.u_prev, dt);
        let m = p.model;
        let ff = if p.feedforward {
            (r.ddf + m.a1 * r.df + m.a2 * r.f) / m.b
        } else {
            0.0
        };
        let e = r.f - force_n;
        let without_i = ff + p.kp * e + p.kd * (r.df - v) - d_hat;
        let lim = p.torque_limit_nm;
        let integral =
            integrate_unless_saturated(self.integral_nm, p.ki * e * dt, without_i, e, lim);
        let mut bump = self.bump;
        let u = bump.apply(without_i + integral, dt).clamp(-lim, lim);
        if !(u.is_finite() && d_hat.is_finite()) {
            return Err(ControlFault::NonFinite("dobc command"));
        }
        self.q_pinv = q_pinv;
        self.q_u = q_u;
        self.deriv = deriv;
        self.settle = false;
        self.d_hat = d_hat;
        self.integral_nm = integral;
        self.bump = bump;
        self.force = force_n;
        self.u_prev = u;
        Ok(u)
    }

    fn reset_to(&mut self, force_n: f64, applied_u: f64) {
        (self.force, self.u_prev) = restart_point(force_n, applied_u);
        self.settle = true;
        self.integral_nm = 0.0;
        self.bump.arm(self.u_prev);
    }

    fn estimates(&self) -> Estimates {
        Estimates {
            force: self.force,
            force_rate: self.deriv.value(),
            disturbance: self.d_hat,
            alpha: self.params.model.b,
        }
    }
}
