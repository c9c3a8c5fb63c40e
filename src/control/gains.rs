//! Controller gains as people give them (a few named keys) applied over a law's full parameter set, and the
//! ranges they may take: checked the same way at start-up, on SIGHUP, from the control socket and by the loop
//! (which applies a retune itself). Pure: no IO, no allocation.

use crate::control::{ControlConfigError, Controller, Gains, NominalModel};

/// The gain keys a person may set (one representation: the socket's `gains` body, the loop's retune).
pub use sead_wire::GainKeys;

/// `entries()`'s keys as the configuration names them (errors point at `[controller]`).
const CONFIG_KEYS: [&str; 6] = [
    "controller.wc",
    "controller.wo",
    "controller.alpha0",
    "controller.kp",
    "controller.ki",
    "controller.kd",
];

#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum GainError {
    #[error("{key} does not apply to the {law} controller")]
    NotForLaw {
        key: &'static str,
        law: &'static str,
    },
    #[error("{key} = {value}: {problem}")]
    Invalid {
        key: &'static str,
        value: f64,
        problem: &'static str,
    },
    #[error("controller.{field}: {reason}")]
    Law {
        field: &'static str,
        reason: &'static str,
    },
    #[error("controller: {0}")]
    Discretization(&'static str),
    #[error("{key} = {value}: outside the allowed range {min} to {max} ([limits] {limit_key})")]
    OutOfRange {
        key: &'static str,
        value: f64,
        min: f64,
        max: f64,
        limit_key: &'static str,
    },
}

impl GainError {
    pub fn key(&self) -> &'static str {
        match self {
            GainError::NotForLaw { key, .. }
            | GainError::Invalid { key, .. }
            | GainError::OutOfRange { key, .. } => key,
            GainError::Law { .. } | GainError::Discretization(_) => "controller",
        }
    }
}

fn set(slot: &mut f64, key: &'static str, v: Option<f64>) -> Result<(), GainError> {
    if let Some(v) = v {
        if !(v.is_finite() && v > 0.0) {
            return Err(GainError::Invalid {
                key,
                value: v,
                problem: "must be a finite number greater than 0",
            });
        }
        *slot = v;
    }
    Ok(())
}

fn refuse(law: &'static str, pairs: &[(&'static str, Option<f64>)]) -> Result<(), GainError> {
    match pairs.iter().find(|(_, v)| v.is_some()) {
        Some((key, _)) => Err(GainError::NotForLaw { key, law }),
        None => Ok(()),
    }
}

/// `base` with the given keys replaced; the result is a valid parameter set for the law or an error naming
/// the key. `torque_limit_nm` (the configured limit) always overrides the law's own.
pub fn apply(base: Gains, k: &GainKeys, torque_limit_nm: f64) -> Result<Gains, GainError> {
    let law = base.kind().name();
    let mut g = base;
    match &mut g {
        Gains::Eeso(p) => {
            mffc(law, k, &mut p.wc, &mut p.wo, &mut p.alpha0)?;
            p.torque_limit_nm = torque_limit_nm;
        }
        Gains::Leso(p) => {
            mffc(law, k, &mut p.wc, &mut p.wo, &mut p.alpha)?;
            p.torque_limit_nm = torque_limit_nm;
        }
        Gains::PidFc(p) => {
            refuse(law, &mffc_keys(k))?;
            set(&mut p.kp, "controller.kp", k.kp)?;
            set(&mut p.ki, "controller.ki", k.ki)?;
            set(&mut p.kd, "controller.kd", k.kd)?;
            p.torque_limit_nm = torque_limit_nm;
        }
        Gains::Dobc(p) => {
            refuse(law, &mffc_keys(k))?;
            refuse(law, &[("controller.ki", k.ki)])?;
            set(&mut p.kp, "controller.kp", k.kp)?;
            set(&mut p.kd, "controller.kd", k.kd)?;
            p.torque_limit_nm = torque_limit_nm;
        }
    }
    // The law's own checks (and its discretisation) decide the rest.
    Controller::new(g).map_err(|e| match e {
        ControlConfigError::Invalid { field, reason } => GainError::Law { field, reason },
        ControlConfigError::Discretization(why) => GainError::Discretization(why),
    })?;
    Ok(g)
}

fn mffc_keys(k: &GainKeys) -> [(&'static str, Option<f64>); 3] {
    [
        ("controller.wc", k.wc),
        ("controller.wo", k.wo),
        ("controller.alpha0", k.alpha0),
    ]
}

/// The two MFFC laws take the same keys; `alpha` is EESO's initial α0 or LESO's fixed α.
fn mffc(
    law: &'static str,
    k: &GainKeys,
    wc: &mut f64,
    wo: &mut f64,
    alpha: &mut f64,
) -> Result<(), GainError> {
    refuse(
        law,
        &[
            ("controller.kp", k.kp),
            ("controller.ki", k.ki),
            ("controller.kd", k.kd),
        ],
    )?;
    set(wc, "controller.wc", k.wc)?;
    set(wo, "controller.wo", k.wo)?;
    set(alpha, "controller.alpha0", k.alpha0)?;
    observer_faster(*wc, *wo)
}

fn observer_faster(wc: f64, wo: f64) -> Result<(), GainError> {
    if wo < wc {
        return Err(GainError::Invalid {
            key: "controller.wo",
            value: wo,
            problem: "the observer must be at least as fast as the controller (wo >= wc)",
        });
    }
    Ok(())
}

impl GainError {
    /// What is wrong, without the key (for messages that name the key themselves).
    pub fn problem(&self) -> String {
        match self {
            GainError::NotForLaw { law, .. } => format!("does not apply to the {law} controller"),
            GainError::Invalid { problem, .. } => (*problem).to_string(),
            GainError::Law { field, reason } => format!("{field}: {reason}"),
            GainError::Discretization(why) => (*why).to_string(),
            GainError::OutOfRange {
                min,
                max,
                limit_key,
                ..
            } => format!("outside the allowed range {min} to {max} ([limits] {limit_key})"),
        }
    }
}

/// The value `k` gives for a dotted key such as `controller.wc`.
pub fn value_of(k: &GainKeys, key: &str) -> Option<f64> {
    match key.strip_prefix("controller.")? {
        "wc" => k.wc,
        "wo" => k.wo,
        "alpha0" => k.alpha0,
        "kp" => k.kp,
        "ki" => k.ki,
        "kd" => k.kd,
        _ => None,
    }
}

/// The ranges the live gains must stay in (`[limits]` `wc_max`, `wo_max`, `alpha0_min`, `alpha0_max`,
/// `kp_max`, `ki_max`, `kd_max`), whoever sets them: the configuration, SIGHUP, the socket. Checked by the
/// loop, the one writer of the running gains, before it applies them. Every lower bound of a bandwidth or
/// PID gain is 0 (exclusive; the laws refuse 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GainRanges {
    pub wc_max: f64,
    pub wo_max: f64,
    pub alpha0_min: f64,
    pub alpha0_max: f64,
    pub kp_max: f64,
    pub ki_max: f64,
    pub kd_max: f64,
}

/// Default highest observer / controller bandwidth as a fraction of the Nyquist rate π/T (2356 rad/s at
/// 1 kHz, 236 rad/s at 100 Hz): the discrete poles stay on the positive real axis (e^{-ωT} ≥ 0.095) and the
/// bandwidth below the rate the loop can represent; `gains wo=1e6` is refused at any period up to 1 ms.
pub const BANDWIDTH_NYQUIST_FRACTION: f64 = 0.75;
/// Highest bandwidth a `[limits]` key may raise the range to, as a fraction of the Nyquist rate.
pub const BANDWIDTH_NYQUIST_CAP: f64 = 1.0;

impl GainRanges {
    /// Defaults from the loop period: bandwidths up to three quarters of the Nyquist rate, PID gains up to the
    /// pole-placement gains of the nominal model at that bandwidth, α0 over the EESO's default projection.
    pub fn for_period(period_s: f64) -> Self {
        let w = BANDWIDTH_NYQUIST_FRACTION * std::f64::consts::PI / period_s;
        let m = NominalModel::default();
        Self {
            wc_max: w,
            wo_max: w,
            alpha0_min: 1e3,
            alpha0_max: 1e10,
            kp_max: 3.0 * w * w / m.b,
            ki_max: w * w * w / m.b,
            kd_max: 3.0 * w / m.b,
        }
    }

    /// One key's value (`controller.wc` ...) inside its range; the law decides elsewhere which keys apply.
    pub fn check_key(&self, key: &'static str, v: f64) -> Result<(), GainError> {
        let (min, max, limit_key) = match key {
            "controller.wc" => (0.0, self.wc_max, "wc_max"),
            "controller.wo" => (0.0, self.wo_max, "wo_max"),
            "controller.alpha0" => (self.alpha0_min, self.alpha0_max, "alpha0_min / alpha0_max"),
            "controller.kp" => (0.0, self.kp_max, "kp_max"),
            "controller.ki" => (0.0, self.ki_max, "ki_max"),
            _ => (0.0, self.kd_max, "kd_max"),
        };
        if v.is_finite() && v > 0.0 && v >= min && v <= max {
            Ok(())
        } else {
            Err(GainError::OutOfRange {
                key,
                value: v,
                min,
                max,
                limit_key,
            })
        }
    }

    /// Every key `k` gives inside its range.
    pub fn check_keys(&self, k: &GainKeys) -> Result<(), GainError> {
        for (key, (_, v)) in CONFIG_KEYS.into_iter().zip(k.entries()) {
            if let Some(v) = v {
                self.check_key(key, v)?;
            }
        }
        Ok(())
    }

    /// `g` is inside every range that applies to its law.
    pub fn check(&self, g: &Gains) -> Result<(), GainError> {
        let k = keys_of(g);
        self.check_keys(&k)
    }
}

/// The keys that describe `g`'s tuning (what a `gains` reply shows the loop runs).
pub fn keys_of(g: &Gains) -> GainKeys {
    match g {
        Gains::Eeso(p) => GainKeys {
            wc: Some(p.wc),
            wo: Some(p.wo),
            alpha0: Some(p.alpha0),
            ..GainKeys::default()
        },
        Gains::Leso(p) => GainKeys {
            wc: Some(p.wc),
            wo: Some(p.wo),
            alpha0: Some(p.alpha),
            ..GainKeys::default()
        },
        Gains::PidFc(p) => GainKeys {
            kp: Some(p.kp),
            ki: Some(p.ki),
            kd: Some(p.kd),
            ..GainKeys::default()
        },
        Gains::Dobc(p) => GainKeys {
            kp: Some(p.kp),
            kd: Some(p.kd),
            ..GainKeys::default()
        },
    }
}
