//! Force controllers. Pure: each is a plain struct stepped with the sample period passed in; no IO, no clock,
//! no allocation in `step`.
//!
//! The laws: EESO-MFFC (`eeso`, the paper's controller), LESO-MFFC (`leso`), PID with friction compensation
//! (`pid_fc`) and DOBC (`dobc`). `Controller` (`switching`) holds any of them and retunes or switches at run
//! time without a command step. `reference` and `modes` produce F_d, F_d', F_d''. Parameters are validated
//! (`params`) before anything is built.

mod bumpless;
pub mod dobc;
pub mod eeso;
pub mod eso;
pub mod filters;
pub mod gains;
pub mod ipd;
pub mod leso;
pub mod modes;
pub mod params;
pub mod pid_fc;
pub mod reference;
pub mod switching;

pub use dobc::Dobc;
pub use eeso::EesoMffc;
pub use leso::LesoMffc;
pub use modes::{ImpedanceParams, JointState, Mode, ModeKind};
pub use params::{
    AlphaAdaptation, ControlConfigError, DEFAULT_BANDWIDTH, Discretization, DobcParams, EesoParams,
    FrictionModel, K_M_NM_PER_A, LesoParams, NominalModel, PidFcParams,
};
pub use pid_fc::PidFc;
pub use reference::{PrefilterParams, SetpointFilter, Trajectory};
pub use switching::{Controller, ControllerKind, Gains};

/// The desired force and its first two derivatives (N, N/s, N/s²).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reference {
    pub f: f64,
    pub df: f64,
    pub ddf: f64,
}

/// What a controller currently believes (for telemetry); fields it does not estimate are NaN-free zeros.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Estimates {
    /// Filtered / observed force (N).
    pub force: f64,
    /// Observed force rate (N/s).
    pub force_rate: f64,
    /// Lumped disturbance d̂ (N/s²).
    pub disturbance: f64,
    /// Input gain α̂ (N/s² per Nm).
    pub alpha: f64,
}

/// A controller refused to produce a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ControlFault {
    #[error("controller state became non-finite ({0})")]
    NonFinite(&'static str),
    #[error("sample period must be finite and > 0")]
    BadPeriod,
}

/// The commands of the last few periods, newest first.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct InputHistory([f64; params::MAX_INPUT_DELAY + 1]);

impl InputHistory {
    pub(crate) fn filled(u: f64) -> Self {
        InputHistory([u; params::MAX_INPUT_DELAY + 1])
    }

    pub(crate) fn push(&mut self, u: f64) {
        self.0.rotate_right(1);
        self.0[0] = u;
    }

    /// The last command returned.
    pub(crate) fn last(&self) -> f64 {
        self.0[0]
    }

    /// The command that acted over the last period when the drive applies commands `delay` periods late.
    pub(crate) fn acting(&self, delay: usize) -> f64 {
        self.0[delay.min(params::MAX_INPUT_DELAY)]
    }
}

/// Refuse non-finite inputs and a bad period before any state is touched.
pub(crate) fn finite_inputs(force_n: f64, r: &Reference, dt: f64) -> Result<(), ControlFault> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(ControlFault::BadPeriod);
    }
    if !(force_n.is_finite() && r.f.is_finite() && r.df.is_finite() && r.ddf.is_finite()) {
        return Err(ControlFault::NonFinite("input"));
    }
    Ok(())
}

/// The contract every force controller keeps.
pub trait ForceController {
    /// One control period: the measured force (N), the reference, the sample period (s). Returns the motor
    /// torque command (Nm), already within the controller's limit; the controller's own state has seen exactly
    /// this limited command (anti-windup).
    fn step(&mut self, force_n: f64, reference: &Reference, dt: f64) -> Result<f64, ControlFault>;
    /// Bumpless hand-over: re-initialise from a measured force and the command that was last applied.
    fn reset_to(&mut self, force_n: f64, applied_u: f64);
    /// Current estimates, for telemetry.
    fn estimates(&self) -> Estimates;
}
