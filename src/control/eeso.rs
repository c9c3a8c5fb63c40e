//! EESO-MFFC (31)-(33): the observer tracks (F, F', F''), a projected gradient estimator splits the observed
//! acceleration into d̂ + α̂·u, and the iPD law (33) divides by α̂.
//!
//! Adaptation beyond the paper. The paper's single γ for θ = (d, α) cannot span α0 = 1e4 … 1e8: with u in Nm
//! (|u| ≲ 0.1) the α direction of the regressor (1, u) is 1e-2 … 1e-6 of the d direction, and the α̂ that
//! has to be reached differs by four decades. So d̂ and α̂ have separate gains, and `LogNormalized` (the
//! default until issue 10, kept) adapts ln α̂ with a normalized step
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
//! The α̂ update that knows when it has no information (issue 10). With the normalized gradient above,
//! α̂ dipped at every friction reversal of a slow sine (there u ≈ −d: the screw sticks, the command moves
//! and F'' does not, and the regression reads "α is small"); in the daemon's run (20 N, 0.5 Hz) it fell to
//! ~2e4, 1/α̂ raised the loop gain and the command chattered into the torque limit on ~1 % of the cycles.
//! The default is now a bounded-covariance recursive least squares on θ = ln α̂ (`AlphaAdaptation::Rls`),
//! on the same filtered, high-passed regression (regressor φ = α̂·u_f, error w):
//!
//!   P⁻ = min(P + q·T, P_max),   K = P⁻φ / (ν² + φ²P⁻),   Δθ = clamp(K·w, ±step_max),
//!   P  = P⁻ − (taken share of the step)·(P⁻ − P⁻ν²/(ν² + φ²P⁻)).
//!
//! Without excitation (φ ≈ 0: a constant command, u ≈ −d at rest) K ≈ 0 and α̂ does not move, while P
//! grows only slowly (q) and never beyond P_max; with excitation the step is the least-squares one weighted
//! by what the data has already said, so one reversal cannot undo what seconds of tracking established.
//! Clamping a step also limits how much the covariance shrinks, so a start decades off α0 keeps its gain
//! until α̂ has arrived. Default: ν = 500 N/s², q = 0.01 /s, P_max = 1000, step_max = 0.3, highpass 5 rad/s,
//! no dead zone.
//!
//! How it was chosen (`sea-sim experiment alpha-update --plants 50`; the robustness plants were fixed
//! before any of this was tuned). Columns: the daemon's run offline (`smoothness`: RMSE N, command TV
//! Nm/s, % cycles at the 0.15 Nm limit), the largest max/min over α0 of the full alpha sweep on noise seeds
//! 1-5 (0.3 / 3 Hz), the largest RMSE ratio to the old update at the same α0, Hz and seed, and EESO-MFFC's
//! worst RMSE on the 50 robustness plants (tracking 0.3 / 3 Hz, zero force, impedance), its zero-force
//! median (DOBC's: 7.00 N) and unstable runs:
//!
//! | update | RMSE | TV | lim% | spread .3/3 | ratio | worst .3 / 3 / zf / imp | zf med | unst |
//! |---|---|---|---|---|---|---|---|---|
//! | log-normalized γ 150 (before) | 1.52 | 3.74 | 1.07 | 1.12 / 1.11 | 1.00 | 6.2 / 13.5 / 51.9 / 28.9 | 10.5 | 0 |
//! | gradient (paper) γ 1e8 | 192 | 101 | 50 | - | 77 | all 200 runs unstable | - | 200 |
//! | σ-mod σ 2, τ 5 s | 1.55 | 2.66 | 0.03 | 1.26 / 1.06 | 1.16 | 6.7 / 13.7 / 41.1 / 28.8 | 10.5 | 0 |
//! | σ-mod σ 5, τ 5 s | 1.61 | 2.17 | 0 | 1.41 / 1.08 | 1.40 | 7.0 / 13.8 / 37.9 / 26.1 | 10.7 | 0 |
//! | dead zone δ 1000 | 1.40 | 2.50 | 0 | 1.32 / 1.09 | 1.02 | 4.6 / 13.9 / 50.9 / 30.2 | 8.9 | 0 |
//! | dead zone δ 2000 | 1.46 | 1.98 | 0 | 1.42 / 1.05 | 1.16 | 4.4 / 13.8 / 40.0 / 20.9 | 7.1 | 0 |
//! | dead zone δ 3000 | 3.07 | 0.72 | 0 | 1.23 / 1.04 | 1.68 | 4.2 / 13.8 / 32.8 / 15.2 | 6.9 | 0 |
//! | RLS ν 1000, q .01, P≤10, step .05 | 1.38 | 2.60 | 0 | 1.44 / 1.06 | 1.06 | 4.2 / 14.5 / 20.9 / 13.2 | 6.1 | 0 |
//! | **RLS ν 500, q .01, P≤1000, step .3** | 1.38 | 2.58 | 0 | 1.20 / 1.16 | 1.05 | 4.0 / 14.2 / 34.4 / 15.4 | 6.9 | 0 |
//! | RLS ν 500, q .03, P≤1000, step .3 | 1.32 | 2.61 | 0 | 1.21 / 1.16 | 1.09 | 4.0 / 15.3 / 34.2 / 41.0 | 9.0 | 1 |
//! | RLS ν 500, q .003, P≤1000, step .3 | 1.37 | 2.60 | 0 | 1.20 / 1.15 | 1.07 | 4.2 / 13.7 / 17.5 / 10.6 | 6.1 | 0 |
//! | RLS … q .01 + dead zone δ 1000 | 1.36 | 2.43 | 0 | 1.51 / 1.18 | 1.09 | 5.0 / 14.9 / 46.2 / 14.4 | 7.8 | 0 |
//!
//! Also measured and dropped: the law dividing by a low-passed α̂ (τ = 0.01 … 0.3 s on ln α̂, the estimator
//! unchanged): TV 2.46 … 2.73 Nm/s, α0 spread 1.57 … 3.47 at 0.3 Hz, worst 3 Hz RMSE 19.8 … 38.6 N.
//!
//! The chosen RLS is the only candidate that keeps the α0 spread ≤ 1.2 and every sweep RMSE within 5 % of the
//! old update, and it removes the cycles at the limit, lowers the worst case in three of four robustness
//! tasks and brings the zero-force median below DOBC's. Lower q (0.003) is more robust on the perturbed
//! plants but 7 % worse than before at α0 = 1e8, 3 Hz; σ-modification and the dead zones trade the α0
//! spread for smoothness. What none of them changes: with a frozen α̂ the command's variation is the gain
//! 1/α̂ on the quantized, noisy force (0.094 N/LSB spring pot, differentiated by the ωo = 200 observer), so
//! with ωc, ωo and the limits fixed it falls only as the tracking error rises. `sea-sim experiment
//! smoothness` shows each law's front on the daemon's run: at ≤ 1.6 N none gets below ~1.4-1.7 Nm/s on this
//! pot (EESO frozen α̂ 8e4: 1.70 N / 1.39 Nm/s, 6e4: 1.28 / 2.39; DOBC ω 15: 2.13 / 1.71, ω 20: 0.98 /
//! 2.01; LESO α 2e5: 1.55 / 2.13); with a 4x finer pot a frozen α̂ = 6e4 gives 1.30 N at 0.71 Nm/s, while
//! the adaptive default only drops to 2.04 Nm/s: the rest of its variation is α̂'s own motion.
//! `AlphaAdaptation::Gradient` keeps the paper's form (31) for comparison.
//!
//! How firm the spread is: the friction plant makes these runs sensitive to the last bit; dividing by
//! exp(ln α̂) instead of α̂ moved the old update's 0.3 Hz spread from 1.12 to 1.20. The chosen update's is
//! 1.20 at most on seeds 1-5 (which the choice used) but 1.26 and 1.21 on seeds 6 and 7 (1.08 … 1.14 on 8-10);
//! its worst RMSE over α0 there (2.03 N) is still below the old update's best (2.51 N on seed 1).
//!
//! Default tuning (`EesoParams::default`): ωc = 10, ωo = 200 (the paper's), ZOH, γ_d = 30, the RLS above,
//! α0 = 1e6, α ∈ [1e3, 1e10], one period of input delay. With it the 40 N tracking RMSE stays within 1.2x
//! over α0 = 1e4 … 1e8 at 0.3 and 3 Hz on noise seeds 1-5 (`sea-sim experiment alpha-sweep --seed N`).
//!
//! Known limit, zero force on stiff, delayed plants: in `robustness` the worst zero-force runs are plants
//! with a stiffer spring and lighter rotor (b ×1.7 … 1.9), friction ×1.7 and current lag ×2 … 2.4 plus two
//! extra periods of delay; EESO-MFFC's higher effective loop gain (α̂ settles near 6e4 … 1e5, below b)
//! loses phase there and reflects up to 34 N RMS where DOBC's lower-gain loop stays below 15 N.

use super::bumpless::{Bump, restart_point};
use super::eso::Eso3;
use super::ipd::IpdGains;
use super::params::{AlphaAdaptation, ControlConfigError, EesoParams};
use super::{ControlFault, Estimates, ForceController, InputHistory, Reference, finite_inputs};

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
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
                dead_zone,
                ..
            } => {
                let p = (cov + drift * dt).min(p_max);
                let den = nu * nu + au * au * p;
                let keep = dead_zone_weight(w, dead_zone);
                // One sample never moves α̂ by more than a factor e^±max_step; the covariance only
                // shrinks by the share of the least-squares step that was taken, so a clamped start
                // (α0 decades off) keeps its gain until α̂ has got there.
                let full = keep * p * au * w / den;
                let step = full.clamp(-max_step, max_step);
                let taken = if full == 0.0 {
                    keep
                } else {
                    keep * step / full
                };
                cov = p - taken * (p - p * nu * nu / den);
                alpha * step.exp()
            }
            AlphaAdaptation::DeadZone {
                gamma, nu, width, ..
            } => alpha * (dead_zone_weight(w, width) * normalized(gamma, nu)).exp(),
        };
        (next.clamp(low, high), mean, cov)
    }
}

/// max(0, 1 − (δ/w)²): 0 inside the dead zone |w| ≤ δ, → 1 far outside it.
fn dead_zone_weight(w: f64, width: f64) -> f64 {
    if width <= 0.0 {
        1.0
    } else if w.abs() > width {
        1.0 - (width / w).powi(2)
    } else {
        0.0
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dead_zone_weight_is_zero_inside_and_tends_to_one_outside() {
        assert_eq!(dead_zone_weight(5.0, 0.0), 1.0);
        assert_eq!(dead_zone_weight(-999.0, 1000.0), 0.0);
        assert_eq!(dead_zone_weight(1000.0, 1000.0), 0.0);
        assert!((dead_zone_weight(-2000.0, 1000.0) - 0.75).abs() < 1e-12);
        assert!(dead_zone_weight(1e6, 1000.0) > 0.999);
    }

    #[test]
    fn rls_covariance_stays_within_zero_and_its_bound() {
        let p = EesoParams::default();
        let AlphaAdaptation::Rls { p_max, .. } = p.adaptation else {
            panic!("the default is RLS");
        };
        let mut c = EesoMffc::new(p).unwrap();
        assert_eq!(c.cov, p_max);
        let mut seen_shrink = false;
        for k in 0..5000 {
            let t = k as f64 * 1e-3;
            let r = Reference {
                f: 20.0 * (3.0 * t).sin(),
                df: 60.0 * (3.0 * t).cos(),
                ddf: -180.0 * (3.0 * t).sin(),
            };
            // A crude plant: the force follows the command with a gain and some noise.
            let f = 0.9 * r.f + 0.3 * ((k * 7919) % 13) as f64 / 13.0;
            c.step(f, &r, 1e-3).unwrap();
            assert!(c.cov > 0.0 && c.cov <= p_max, "P = {}", c.cov);
            seen_shrink |= c.cov < 0.5 * p_max;
        }
        assert!(seen_shrink, "excitation never reduced P");
    }
}
