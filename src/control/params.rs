//! Parameter structs the daemon maps its configuration onto, and their validation. Every constructor in
//! `control/` validates first, so a controller can never be built from a bad parameter set.

/// A parameter failed validation; `field` names it as the params struct spells it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ControlConfigError {
    #[error("{field}: {reason}")]
    Invalid {
        field: &'static str,
        reason: &'static str,
    },
    #[error("observer discretization failed: {0}")]
    Discretization(&'static str),
}

pub(crate) fn positive(field: &'static str, v: f64) -> Result<(), ControlConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ControlConfigError::Invalid {
            field,
            reason: "must be finite and > 0",
        })
    }
}

pub(crate) fn non_negative(field: &'static str, v: f64) -> Result<(), ControlConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ControlConfigError::Invalid {
            field,
            reason: "must be finite and >= 0",
        })
    }
}

/// Longest input delay (periods) the controllers model.
pub const MAX_INPUT_DELAY: usize = 2;

fn delay(field: &'static str, d: usize) -> Result<(), ControlConfigError> {
    if d <= MAX_INPUT_DELAY {
        Ok(())
    } else {
        Err(ControlConfigError::Invalid {
            field,
            reason: "must be 0, 1 or 2 periods",
        })
    }
}

/// Motor torque constant of the paper's SEA (Nm/A): drive current i = u / K_M.
pub const K_M_NM_PER_A: f64 = 0.0276;

/// How the extended state observer is turned into a difference equation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Discretization {
    /// Forward Euler of (17)/(31), as the paper runs it; unstable once ωo·T ≥ 2.
    Euler,
    /// Exact zero-order-hold model in current-estimator form, poles at exp(−ωo·T): no ωo·T limit.
    #[default]
    Zoh,
}

/// How EESO-MFFC adapts its input gain α̂ (the default, `Rls`, and how it was chosen: `control::eeso`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum AlphaAdaptation {
    /// The paper's projected gradient (31): α̂' = γ·w·u. Its scale depends on α0 and on u in Nm.
    Gradient { gamma: f64 },
    /// Projected normalized gradient on ln α̂: (ln α̂)' = γ·w·α̂u / (ν² + w² + (α̂u)²). The step is a relative
    /// change bounded by γ/2 per second whatever the magnitude of α0; ν (N/s²) stops noise at rest from
    /// driving it. With `highpass` > 0 (rad/s) the α̂ step regresses the high-passed x̂3 on the high-passed
    /// command, so the slowly varying part (which d̂ is still absorbing) does not drag α̂ along.
    LogNormalized { gamma: f64, nu: f64, highpass: f64 },
    /// `LogNormalized` plus σ-modification toward a slow mean m of ln α̂:
    /// (ln α̂)' = normalized step − σ·(ln α̂ − m), m' = (ln α̂ − m)/τ_m. A dip that the regression only
    /// supports for a moment (a friction reversal) is pulled back; a move the data keeps asking for
    /// drags m along and stays.
    SigmaMod {
        gamma: f64,
        nu: f64,
        highpass: f64,
        /// Leak rate σ toward the mean (1/s).
        sigma: f64,
        /// Time constant τ_m of the slow mean (s).
        mean_tau_s: f64,
    },
    /// Scalar recursive least squares on θ = ln α̂ with the regressor φ = α̂·u_f (high-passed like
    /// `LogNormalized`): gain K = Pφ/(ν² + φ²P), P ← P·ν²/(ν² + φ²P), then P grows by `drift`·dt up to
    /// `p_max`. Without excitation (φ ≈ 0) θ does not move and P stays bounded; with it the step is the
    /// least-squares one, weighted by how much the data has already said.
    Rls {
        /// Prediction-error noise ν (N/s²).
        nu: f64,
        highpass: f64,
        /// Random-walk rate of ln α assumed between samples ((ln units)² per s).
        drift: f64,
        /// Covariance bound ((ln units)²).
        p_max: f64,
        /// Largest change of ln α̂ in one sample.
        max_step: f64,
        /// Dead zone δ (N/s²) on the prediction error: the sample's information is weighted by
        /// max(0, 1 − (δ/w)²), so errors within the observer's noise teach nothing (0: off).
        dead_zone: f64,
    },
    /// `LogNormalized` with a dead zone: the step is scaled by max(0, 1 − (δ/w)²) on the high-passed
    /// prediction error w, so errors within the observer's noise level δ (N/s²) move nothing.
    DeadZone {
        gamma: f64,
        nu: f64,
        highpass: f64,
        /// Dead-zone width δ (N/s²).
        width: f64,
    },
}

impl AlphaAdaptation {
    fn validate(&self) -> Result<(), ControlConfigError> {
        match *self {
            AlphaAdaptation::Gradient { gamma } => non_negative("adaptation.gamma", gamma),
            AlphaAdaptation::LogNormalized {
                gamma,
                nu,
                highpass,
            } => {
                non_negative("adaptation.gamma", gamma)?;
                non_negative("adaptation.highpass", highpass)?;
                positive("adaptation.nu", nu)
            }
            AlphaAdaptation::SigmaMod {
                gamma,
                nu,
                highpass,
                sigma,
                mean_tau_s,
            } => {
                non_negative("adaptation.gamma", gamma)?;
                non_negative("adaptation.highpass", highpass)?;
                positive("adaptation.nu", nu)?;
                non_negative("adaptation.sigma", sigma)?;
                positive("adaptation.mean_tau_s", mean_tau_s)
            }
            AlphaAdaptation::Rls {
                nu,
                highpass,
                drift,
                p_max,
                max_step,
                dead_zone,
            } => {
                positive("adaptation.nu", nu)?;
                non_negative("adaptation.highpass", highpass)?;
                non_negative("adaptation.drift", drift)?;
                positive("adaptation.p_max", p_max)?;
                positive("adaptation.max_step", max_step)?;
                non_negative("adaptation.dead_zone", dead_zone)
            }
            AlphaAdaptation::DeadZone {
                gamma,
                nu,
                highpass,
                width,
            } => {
                non_negative("adaptation.gamma", gamma)?;
                non_negative("adaptation.highpass", highpass)?;
                positive("adaptation.nu", nu)?;
                non_negative("adaptation.width", width)
            }
        }
    }

    /// High-pass corner (rad/s) of the α̂ regression; 0 for the paper's gradient.
    pub fn highpass(&self) -> f64 {
        match *self {
            AlphaAdaptation::Gradient { .. } => 0.0,
            AlphaAdaptation::LogNormalized { highpass, .. }
            | AlphaAdaptation::SigmaMod { highpass, .. }
            | AlphaAdaptation::Rls { highpass, .. }
            | AlphaAdaptation::DeadZone { highpass, .. } => highpass,
        }
    }
}

/// EESO-MFFC (31)-(33).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EesoParams {
    /// Control bandwidth ωc (rad/s): kp = ωc², kd = 2ωc (14).
    pub wc: f64,
    /// Observer bandwidth ωo (rad/s): l = (3ωo, 3ωo², ωo³) (37).
    pub wo: f64,
    pub discretization: Discretization,
    /// Initial input gain α0 (N/s² per Nm).
    pub alpha0: f64,
    /// Projection bounds α_low ≤ α̂ ≤ α_high (α_low > 0 keeps (33) non-singular).
    pub alpha_low: f64,
    pub alpha_high: f64,
    /// Gain of d̂' = γ_d·w (1/s).
    pub gamma_d: f64,
    pub adaptation: AlphaAdaptation,
    /// Control periods between returning a command and the drive applying it (0 ..= 2); the estimator
    /// regresses on the command that really acted.
    pub input_delay: usize,
    /// |u| ≤ this (Nm); the observer and the estimator see the limited command.
    pub torque_limit_nm: f64,
}

impl Default for EesoParams {
    fn default() -> Self {
        EesoParams {
            wc: DEFAULT_BANDWIDTH,
            wo: 20.0 * DEFAULT_BANDWIDTH,
            discretization: Discretization::Zoh,
            alpha0: 1e6,
            alpha_low: 1e3,
            alpha_high: 1e10,
            gamma_d: 30.0,
            adaptation: AlphaAdaptation::Rls {
                nu: 500.0,
                highpass: 5.0,
                drift: 0.01,
                p_max: 1000.0,
                max_step: 0.3,
                dead_zone: 0.0,
            },
            input_delay: 1,
            torque_limit_nm: 5.0 * K_M_NM_PER_A,
        }
    }
}

impl EesoParams {
    pub fn validate(self) -> Result<Self, ControlConfigError> {
        positive("wc", self.wc)?;
        positive("wo", self.wo)?;
        positive("alpha0", self.alpha0)?;
        positive("alpha_low", self.alpha_low)?;
        if !(self.alpha_high.is_finite() && self.alpha_high >= self.alpha_low) {
            return Err(ControlConfigError::Invalid {
                field: "alpha_high",
                reason: "must be finite and >= alpha_low",
            });
        }
        if self.alpha0 < self.alpha_low || self.alpha0 > self.alpha_high {
            return Err(ControlConfigError::Invalid {
                field: "alpha0",
                reason: "must lie in [alpha_low, alpha_high]",
            });
        }
        non_negative("gamma_d", self.gamma_d)?;
        self.adaptation.validate()?;
        delay("input_delay", self.input_delay)?;
        positive("torque_limit_nm", self.torque_limit_nm)?;
        Ok(self)
    }
}

/// LESO-MFFC (17)-(19) with a fixed α.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LesoParams {
    pub wc: f64,
    pub wo: f64,
    pub discretization: Discretization,
    /// Input gain α (N/s² per Nm).
    pub alpha: f64,
    /// Control periods between returning a command and the drive applying it (0 ..= 2).
    pub input_delay: usize,
    pub torque_limit_nm: f64,
}

impl Default for LesoParams {
    fn default() -> Self {
        LesoParams {
            wc: DEFAULT_BANDWIDTH,
            wo: 20.0 * DEFAULT_BANDWIDTH,
            discretization: Discretization::Zoh,
            alpha: 1e6,
            input_delay: 1,
            torque_limit_nm: 5.0 * K_M_NM_PER_A,
        }
    }
}

impl LesoParams {
    pub fn validate(self) -> Result<Self, ControlConfigError> {
        positive("wc", self.wc)?;
        positive("wo", self.wo)?;
        positive("alpha", self.alpha)?;
        delay("input_delay", self.input_delay)?;
        positive("torque_limit_nm", self.torque_limit_nm)?;
        Ok(self)
    }
}

/// The static friction model (62) in amps of drive current as a function of force velocity v (N/s):
/// i(v) = scale·(coulomb + stribeck·e^(−|v/v_s|) + viscous·|v|)·sat(v/v_s).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrictionModel {
    pub scale: f64,
    pub coulomb_a: f64,
    pub stribeck_a: f64,
    /// A per N/s.
    pub viscous: f64,
    /// Velocity scale v_s (N/s) of both the Stribeck decay and the saturation.
    pub v_s: f64,
}

impl Default for FrictionModel {
    fn default() -> Self {
        FrictionModel {
            scale: 2.0,
            coulomb_a: 0.22,
            stribeck_a: 0.08,
            viscous: 0.0005,
            v_s: 2.0,
        }
    }
}

impl FrictionModel {
    pub fn validate(self) -> Result<Self, ControlConfigError> {
        non_negative("friction.scale", self.scale)?;
        non_negative("friction.coulomb_a", self.coulomb_a)?;
        non_negative("friction.stribeck_a", self.stribeck_a)?;
        non_negative("friction.viscous", self.viscous)?;
        positive("friction.v_s", self.v_s)?;
        Ok(self)
    }

    /// Compensating current (A) at force velocity `v` (N/s).
    pub fn current_a(&self, v: f64) -> f64 {
        let mag = self.coulomb_a
            + self.stribeck_a * (-(v / self.v_s).abs()).exp()
            + self.viscous * v.abs();
        self.scale * mag * (v / self.v_s).clamp(-1.0, 1.0)
    }
}

/// PID with friction compensation (63).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PidFcParams {
    /// Nm/N.
    pub kp: f64,
    /// Nm/(N s).
    pub ki: f64,
    /// Nm s/N.
    pub kd: f64,
    /// Bandwidth (rad/s) of the first-order filtered derivative of the force.
    pub derivative_bw: f64,
    /// `None` turns the compensation off (plain PID).
    pub friction: Option<FrictionModel>,
    pub torque_limit_nm: f64,
}

/// Feedback bandwidth (rad/s) every default tuning shares: the paper's ωc. The baselines are placed on the
/// nominal model (61) at the same bandwidth, so the comparison is between structures, not between how hard
/// each loop is pushed.
pub const DEFAULT_BANDWIDTH: f64 = 10.0;

impl Default for PidFcParams {
    /// Pole placement on (61) at `DEFAULT_BANDWIDTH`, friction model (62).
    fn default() -> Self {
        PidFcParams::pole_placement(&NominalModel::default(), DEFAULT_BANDWIDTH)
    }
}

impl PidFcParams {
    /// PID on b/(s² + a1 s + a2) with the closed-loop poles at a triple −ω:
    /// s³ + (a1 + b kd) s² + (a2 + b kp) s + b ki = (s + ω)³ (gains clipped at zero).
    pub fn pole_placement(m: &NominalModel, w: f64) -> Self {
        PidFcParams {
            kp: ((3.0 * w * w - m.a2) / m.b).max(0.0),
            ki: (w * w * w / m.b).max(0.0),
            kd: ((3.0 * w - m.a1) / m.b).max(0.0),
            derivative_bw: 150.0,
            friction: Some(FrictionModel::default()),
            torque_limit_nm: 5.0 * K_M_NM_PER_A,
        }
    }
}

impl PidFcParams {
    pub fn validate(self) -> Result<Self, ControlConfigError> {
        non_negative("kp", self.kp)?;
        non_negative("ki", self.ki)?;
        non_negative("kd", self.kd)?;
        positive("derivative_bw", self.derivative_bw)?;
        if let Some(f) = self.friction {
            f.validate()?;
        }
        positive("torque_limit_nm", self.torque_limit_nm)?;
        Ok(self)
    }
}

/// The identified nominal force model (61): P_n(s) = b / (s² + a1·s + a2), F in N, u in Nm.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NominalModel {
    pub b: f64,
    pub a1: f64,
    pub a2: f64,
}

impl Default for NominalModel {
    fn default() -> Self {
        NominalModel {
            b: 5.915e5,
            a1: 7.738,
            a2: 188.36,
        }
    }
}

impl NominalModel {
    pub fn validate(self) -> Result<Self, ControlConfigError> {
        positive("model.b", self.b)?;
        non_negative("model.a1", self.a1)?;
        non_negative("model.a2", self.a2)?;
        Ok(self)
    }
}

/// Disturbance-observer-based control (fig 9): PD on the nominal model plus a DOB with a 2nd-order Q filter.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DobcParams {
    pub model: NominalModel,
    /// Q(s) = ωq² / (s² + 2ζωq·s + ωq²).
    pub q_bw: f64,
    pub q_damping: f64,
    /// Outer PID (Nm/N, Nm/(N s), Nm s/N).
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub derivative_bw: f64,
    /// Add the nominal model's inverse of the reference, (F_d'' + a1 F_d' + a2 F_d) / b (2-DOF).
    pub feedforward: bool,
    pub torque_limit_nm: f64,
}

impl Default for DobcParams {
    /// The outer PID placed like `PidFcParams::default`, Q at 100 rad/s, no reference feedforward (fig 9).
    fn default() -> Self {
        let pid = PidFcParams::default();
        DobcParams {
            model: NominalModel::default(),
            q_bw: 100.0,
            q_damping: core::f64::consts::FRAC_1_SQRT_2,
            kp: pid.kp,
            ki: pid.ki,
            kd: pid.kd,
            derivative_bw: pid.derivative_bw,
            feedforward: false,
            torque_limit_nm: 5.0 * K_M_NM_PER_A,
        }
    }
}

impl DobcParams {
    pub fn validate(self) -> Result<Self, ControlConfigError> {
        self.model.validate()?;
        positive("q_bw", self.q_bw)?;
        positive("q_damping", self.q_damping)?;
        non_negative("kp", self.kp)?;
        non_negative("ki", self.ki)?;
        non_negative("kd", self.kd)?;
        positive("derivative_bw", self.derivative_bw)?;
        positive("torque_limit_nm", self.torque_limit_nm)?;
        Ok(self)
    }
}
