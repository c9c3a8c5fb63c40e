//! The intelligent PD law (10)/(19)/(33) on the ultra-local model F'' = d + α·u, gains from one bandwidth.

use super::Reference;

/// kp = ωc², kd = 2ωc (14): both closed-loop error poles at −ωc.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IpdGains {
    pub kp: f64,
    pub kd: f64,
}

impl IpdGains {
    pub fn from_bandwidth(wc: f64) -> Self {
        IpdGains {
            kp: wc * wc,
            kd: 2.0 * wc,
        }
    }

    /// The desired force acceleration v = F_d'' + kd(F_d' − F̂') + kp(F_d − F) (N/s²).
    pub fn desired_accel(&self, r: &Reference, force: f64, force_rate: f64) -> f64 {
        r.ddf + self.kd * (r.df - force_rate) + self.kp * (r.f - force)
    }
}
