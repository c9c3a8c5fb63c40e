//! EESO-MFFC (31)-(33): the observer tracks (F, F', F''), a projected gradient estimator splits the observed
//! acceleration into d̂ + α̂·u, and the iPD law (33) divides by α̂.
//!
//! Adaptation beyond the paper. The paper's single γ for θ = (d, α) cannot span α0 = 1e4 … 1e8: with u in Nm
//! (|u| ≲ 0.1) the α direction of the regressor (1, u) is 1e-2 … 1e-6 of the d direction, and the α̂ that
//! has to be reached differs by four decades. So d̂ and α̂ have separate gains, and the default adapts ln α̂
//! with a normalized step
//!
//!   (ln α̂)' = γ_α · w·α̂u / (ν² + w² + (α̂u)²),   w = x̂3 − d̂ − α̂u,
//!
//! the gradient of ½w² in ln α̂ divided by the squared size of the signals: a relative change of α̂,
//! invariant to the scale of α0 and of u and bounded by γ_α/2 per second, so the same γ_α moves α̂ from 1e4
//! or from 1e8 in comparable time; ν (N/s²) keeps observer noise at rest from random-walking α̂; the
//! projection α_low ≤ α̂ ≤ α_high keeps (33) non-singular. Three details make it work on the plant:
//! - Filtered regressor: x̂3 is F'' seen through the observer's own low-pass (ωo/(s+ωo))³, so u goes through
//!   the same filter (and the known command delay) before it is compared with x̂3.
//! - High-passed α̂ step: d̂ (gain γ_d) absorbs the slow part of x̂3, but while it is still winding up that
//!   slow part would drag α̂ (with a wrong α0 the whole error would go into d̂ and stall α̂). The α̂ step
//!   therefore regresses the high-passed x̂3 on the high-passed u_f (`highpass` rad/s).
//! - Separate γ_d: the d̂ loop gain is γ_d·α/α̂, so γ_d is kept moderate (30 /s) and α̂ does the large moves.
//!
//! Default tuning (`EesoParams::default`): ωc = 10, ωo = 200 (the paper's), ZOH, γ_d = 30, γ_α = 150,
//! ν = 500 N/s², highpass = 5 rad/s, α0 = 1e6, α ∈ [1e3, 1e10], one period of input delay. With it the
//! 40 N tracking RMSE stays within 1.1x over α0 = 1e4 … 1e8 at 0.3 and 3 Hz (`sea-sim experiment
//! alpha-sweep`); `AlphaAdaptation::Gradient` keeps the paper's form (31) for comparison.
//!
//! Known limit, zero force (F_d ≡ 0, `sea-sim experiment zero-force`): there the command mostly cancels the
//! disturbance (friction of the spinning screw, −k_l r q̈), so the regression of x̂3 on u is biased toward
//! "u does not move F''": α̂ wanders over 1e4 … 5e5 (b ≈ 5.9e5), lowest where the screw sticks at the ends
//! of the operator's moves, and the raised loop gain then saturates the command.
//! Freezing α̂ there leaves it at α0, where the d̂ loop (gain γ_d·α/α̂) is too slow; a faster γ_d or a
//! symmetric (clamped) log step helps zero force but breaks the α0 spread. With this tuning DOBC (which
//! has the plant's exact nominal model) reflects less force than EESO-MFFC in that experiment.

use super::bumpless::{Bump, restart_point};
use super::eso::Eso3;
use super::ipd::IpdGains;
use super::params::{AlphaAdaptation, ControlConfigError, EesoParams};
use super::{ControlFault, Estimates, ForceController, InputHistory, Reference, finite_inputs};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EesoMffc {
    params: EesoParams,
    gains: IpdGains,
    eso: Eso3,
    d_hat: f64,
    alpha_hat: f64,
    /// Commands of the last periods, newest first: `hist[delay]` is the one that acted on the last sample.
    hist: InputHistory,
    /// The acting command through the observer's own low-pass (ωo/(s+ωo))³, so α̂·u_f lines up in time
    /// with x̂3 (filtered regressor).
    u_f: [f64; 3],
    /// (sample period, e^{−ωo·T}) the regressor filter was last computed for.
    lag: (f64, f64),
    /// High-passed x̂3 and α̂-free regressor for the α̂ step: (previous x̂3, previous u_f, hp x̂3, hp u_f).
    hp: [f64; 4],
    /// Slow mean of ln α̂ (`SigmaMod`) and the covariance of ln α̂ (`Rls`).
    ln_mean: f64,
    cov: f64,
    bump: Bump,
}

impl EesoMffc {
    pub fn new(params: EesoParams) -> Result<Self, ControlConfigError> {
        let params = params.validate()?;
        Ok(EesoMffc {
            params,
            gains: IpdGains::from_bandwidth(params.wc),
            eso: Eso3::new(params.wo, params.discretization),
            d_hat: 0.0,
            alpha_hat: params.alpha0,
            hist: InputHistory::default(),
            u_f: [0.0; 3],
            lag: (0.0, 0.0),
            hp: [0.0; 4],
            ln_mean: params.alpha0.ln(),
            cov: initial_cov(&params.adaptation),
            bump: Bump::default(),
        })
    }

    pub fn params(&self) -> &EesoParams {
        &self.params
    }

    /// New gains at run time, keeping the estimates (α̂ is kept; α0 only matters at construction and
    /// `reset_alpha`). The command is continuous across the change.
    pub fn retune(&mut self, params: EesoParams) -> Result<(), ControlConfigError> {
        let params = params.validate()?;
        self.params = params;
        self.gains = IpdGains::from_bandwidth(params.wc);
        self.eso.set_bandwidth(params.wo, params.discretization);
        self.lag = (0.0, 0.0);
        self.alpha_hat = self.alpha_hat.clamp(params.alpha_low, params.alpha_high);
        self.ln_mean = self
            .ln_mean
            .clamp(params.alpha_low.ln(), params.alpha_high.ln());
        if self.cov <= 0.0 {
            self.cov = initial_cov(&params.adaptation);
        }
        self.bump.arm(self.hist.last());
        Ok(())
    }

    /// Restart the input-gain estimate from α0.
    pub fn reset_alpha(&mut self) {
        self.alpha_hat = self.params.alpha0;
        self.ln_mean = self.alpha_hat.ln();
        self.cov = initial_cov(&self.params.adaptation);
        self.bump.arm(self.hist.last());
    }

    /// The next (α̂, slow mean of ln α̂, covariance) from the prediction error `w` on the regressor `u`.
    fn adapt_alpha(&self, w: f64, u: f64, hp: &[f64; 4], dt: f64) -> (f64, f64, f64) {
        let (low, high) = (self.params.alpha_low, self.params.alpha_high);
        let (alpha, mut mean, mut cov) = (self.alpha_hat, self.ln_mean, self.cov);
        // The regression the log-domain updates use: high-passed, or as it is.
        let (w, u) = if self.params.adaptation.highpass() > 0.0 {
            (hp[2] - alpha * hp[3], hp[3])
        } else {
            (w, u)
        };
        let au = alpha * u;
        let normalized = |gamma: f64, nu: f64| dt * gamma * w * au / (nu * nu + w * w + au * au);
        let next = match self.params.adaptation {
            AlphaAdaptation::Gradient { gamma } => alpha + dt * gamma * w * u,
            AlphaAdaptation::LogNormalized { gamma, nu, .. } => alpha * normalized(gamma, nu).exp(),
            AlphaAdaptation::SigmaMod {
                gamma,
                nu,
                sigma,
                mean_tau_s,
                ..
            } => {
                let ln = alpha.ln();
                mean += dt * (ln - mean) / mean_tau_s;
                (ln + normalized(gamma, nu) - dt * sigma * (ln - mean)).exp()
            }
            AlphaAdaptation::Rls {
                nu,
                drift,
                p_max,
                max_step,
                ..
            } => {
                let p = (cov + drift * dt).min(p_max);
                let den = nu * nu + au * au * p;
                // One sample never moves α̂ by more than a factor e^±max_step; the covariance only
                // shrinks by the share of the least-squares step that was taken, so a clamped start
                // (α0 decades off) keeps its gain until α̂ has got there.
                let full = p * au * w / den;
                let step = full.clamp(-max_step, max_step);
                let taken = if full == 0.0 { 1.0 } else { step / full };
                cov = p - taken * (p - p * nu * nu / den);
                alpha * step.exp()
            }
            AlphaAdaptation::DeadZone {
                gamma, nu, width, ..
            } => {
                let keep = if w.abs() > width {
                    1.0 - (width / w).powi(2)
                } else {
                    0.0
                };
                alpha * (keep * normalized(gamma, nu)).exp()
            }
        };
        (next.clamp(low, high), mean, cov)
    }
}

/// RLS starts as uncertain as it may be; the other updates carry no covariance.
fn initial_cov(a: &AlphaAdaptation) -> f64 {
    match *a {
        AlphaAdaptation::Rls { p_max, .. } => p_max,
        _ => 0.0,
    }
}

impl ForceController for EesoMffc {
    fn step(&mut self, force_n: f64, r: &Reference, dt: f64) -> Result<f64, ControlFault> {
        finite_inputs(force_n, r, dt)?;

        // The observer only commits a finite state, so it can advance in place.
        if !self.eso.update(force_n, 0.0, dt) {
            return Err(ControlFault::NonFinite("observer"));
        }
        let [_, rate, accel] = self.eso.state();
        let acting = self.hist.acting(self.params.input_delay);
        if self.lag.0 != dt {
            self.lag = (dt, (-self.params.wo * dt).exp());
        }
        let a = self.lag.1;
        let mut u_f = self.u_f;
        u_f[0] = a * u_f[0] + (1.0 - a) * acting;
        u_f[1] = a * u_f[1] + (1.0 - a) * u_f[0];
        u_f[2] = a * u_f[2] + (1.0 - a) * u_f[1];
        // Prediction error of the regression x̂3 = d + α·u_f on the command that really acted.
        let w = accel - self.d_hat - self.alpha_hat * u_f[2];
        let d_hat = self.d_hat + dt * self.params.gamma_d * w;
        let mut hp = self.hp;
        let highpass = self.params.adaptation.highpass();
        if highpass > 0.0 {
            let k = 1.0 / (1.0 + highpass * dt);
            hp[2] = k * (hp[2] + accel - hp[0]);
            hp[3] = k * (hp[3] + u_f[2] - hp[1]);
            hp[0] = accel;
            hp[1] = u_f[2];
        }
        let (alpha_hat, ln_mean, cov) = self.adapt_alpha(w, u_f[2], &hp, dt);
        let v = self.gains.desired_accel(r, force_n, rate);
        let mut bump = self.bump;
        let lim = self.params.torque_limit_nm;
        let u = bump.apply((v - d_hat) / alpha_hat, dt).clamp(-lim, lim);
        if !(u.is_finite() && d_hat.is_finite() && alpha_hat.is_finite()) {
            return Err(ControlFault::NonFinite("eeso estimates"));
        }
        self.d_hat = d_hat;
        self.alpha_hat = alpha_hat;
        self.ln_mean = ln_mean;
        self.cov = cov;
        self.bump = bump;
        self.u_f = u_f;
        self.hp = hp;
        self.hist.push(u);
        Ok(u)
    }

    fn reset_to(&mut self, force_n: f64, applied_u: f64) {
        let (f, u) = restart_point(force_n, applied_u);
        self.eso.set_state([f, 0.0, 0.0]);
        // At rest the observed acceleration is zero, so d̂ explains the applied command.
        self.d_hat = -self.alpha_hat * u;
        self.hist = InputHistory::filled(u);
        self.u_f = [u; 3];
        self.hp = [0.0, u, 0.0, 0.0];
        self.bump.arm(u);
    }

    fn estimates(&self) -> Estimates {
        let [force, force_rate, _] = self.eso.state();
        Estimates {
            force,
            force_rate,
            disturbance: self.d_hat,
            alpha: self.alpha_hat,
        }
    }
}
