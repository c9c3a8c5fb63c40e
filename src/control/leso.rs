//! LESO-MFFC (17)-(19): the observer estimates (F, F', d_lumped) with a fixed input gain α and the iPD law
//! cancels d̂. Its performance depends on α (23): too large lowers the bandwidth, too small makes it twitchy.

use super::bumpless::{Bump, restart_point};
use super::eso::Eso3;
use super::ipd::IpdGains;
use super::params::{ControlConfigError, LesoParams};
use super::{ControlFault, Estimates, ForceController, InputHistory, Reference, finite_inputs};

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LesoMffc {
    params: LesoParams,
    gains: IpdGains,
    eso: Eso3,
    hist: InputHistory,
    bump: Bump,
}

impl LesoMffc {
    pub fn new(params: LesoParams) -> Result<Self, ControlConfigError> {
        let params = params.validate()?;
        Ok(LesoMffc {
            params,
            gains: IpdGains::from_bandwidth(params.wc),
            eso: Eso3::new(params.wo, params.discretization),
            hist: InputHistory::default(),
            bump: Bump::default(),
        })
    }

    pub fn params(&self) -> &LesoParams {
        &self.params
    }

    /// New gains at run time. A new α re-labels part of the observed acceleration: z3 is shifted so that
    /// z3 + α·u (the observed F'') is unchanged; the command is continuous across the change.
    pub fn retune(&mut self, params: LesoParams) -> Result<(), ControlConfigError> {
        let params = params.validate()?;
        let mut z = self.eso.state();
        z[2] += (self.params.alpha - params.alpha) * self.hist.acting(self.params.input_delay);
        self.eso.set_state(z);
        self.params = params;
        self.gains = IpdGains::from_bandwidth(params.wc);
        self.eso.set_bandwidth(params.wo, params.discretization);
        self.bump.arm(self.hist.last());
        Ok(())
    }
}

impl ForceController for LesoMffc {
    fn step(&mut self, force_n: f64, r: &Reference, dt: f64) -> Result<f64, ControlFault> {
        finite_inputs(force_n, r, dt)?;
        let alpha = self.params.alpha;

        // The observer only commits a finite state, so it can advance in place.
        if !self.eso.update(
            force_n,
            alpha * self.hist.acting(self.params.input_delay),
            dt,
        ) {
            return Err(ControlFault::NonFinite("observer"));
        }
        let [_, rate, d_hat] = self.eso.state();
        let v = self.gains.desired_accel(r, force_n, rate);
        let mut bump = self.bump;
        let lim = self.params.torque_limit_nm;
        let u = bump.apply((v - d_hat) / alpha, dt).clamp(-lim, lim);
        if !u.is_finite() {
            return Err(ControlFault::NonFinite("leso command"));
        }
        self.bump = bump;
        self.hist.push(u);
        Ok(u)
    }

    fn reset_to(&mut self, force_n: f64, applied_u: f64) {
        let (f, u) = restart_point(force_n, applied_u);
        self.eso.set_state([f, 0.0, -self.params.alpha * u]);
        self.hist = InputHistory::filled(u);
        self.bump.arm(u);
    }

    fn estimates(&self) -> Estimates {
        let [force, force_rate, d] = self.eso.state();
        Estimates {
            force,
            force_rate,
            disturbance: d,
            alpha: self.params.alpha,
        }
    }
}
