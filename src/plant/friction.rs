//! Ball-screw friction torque: Coulomb + Stribeck + viscous with a smooth sign, shaped like eq (62).

use super::params::FrictionParams;

/// Friction torque at the screw (Nm) for a screw speed ω (rad/s); it has the sign of ω (it opposes motion
/// when subtracted). `force_velocity_per_rad_s` = k_l G converts ω into the force velocity (62) is written in.
pub fn screw_friction_torque_nm(
    p: &FrictionParams,
    torque_constant_nm_per_a: f64,
    force_velocity_per_rad_s: f64,
    screw_speed_rad_s: f64,
) -> f64 {
    ScrewFriction::new(p, torque_constant_nm_per_a, force_velocity_per_rad_s)
        .torque_nm(screw_speed_rad_s)
}

/// The friction law with its constants folded, for the plant's right-hand side (evaluated 4× per RK4 step).
///
/// tanh(v/s) = (1 − e^(−2|v|/s)) / (1 + e^(−2|v|/s)) · sign v, and e^(−2|v|/s) = (e^(−|v|/v_s))² when the
/// smoothing s equals the Stribeck velocity v_s (both 2 N/s in (62)): one `exp` serves both terms. The
/// result equals the `tanh` form to within a few ulp of the level (≤ 1e-16 absolute in the sign factor).
/// Above `exact_above` (N/s) the Stribeck term is below half an ulp of the Coulomb level and the smooth sign
/// rounds to 1, so both exponentials are skipped without changing the result.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ScrewFriction {
    /// scale · k_m (Nm per A); 0 turns friction off.
    torque_per_a: f64,
    /// k_l G (N/s per rad/s).
    klg: f64,
    coulomb_a: f64,
    stribeck_a: f64,
    viscous_a_per_n_per_s: f64,
    inv_stribeck_velocity: f64,
    /// 2 / s.
    two_over_smoothing: f64,
    /// s = v_s: the smooth sign reuses the Stribeck exponential.
    shared_exp: bool,
    exact_above: f64,
}

impl ScrewFriction {
    pub(crate) fn new(p: &FrictionParams, torque_constant_nm_per_a: f64, klg: f64) -> Self {
        Self {
            torque_per_a: p.scale * torque_constant_nm_per_a,
            klg,
            coulomb_a: p.coulomb_a,
            stribeck_a: p.stribeck_a,
            viscous_a_per_n_per_s: p.viscous_a_per_n_per_s,
            inv_stribeck_velocity: 1.0 / p.stribeck_velocity_n_per_s,
            two_over_smoothing: 2.0 / p.smoothing_n_per_s,
            shared_exp: p.smoothing_n_per_s == p.stribeck_velocity_n_per_s,
            exact_above: exact_above_n_per_s(p),
        }
    }

    pub(crate) fn torque_nm(&self, screw_speed_rad_s: f64) -> f64 {
        if self.torque_per_a == 0.0 {
            return 0.0;
        }
        let v = self.klg * screw_speed_rad_s;
        let speed = v.abs();
        if speed > self.exact_above {
            let magnitude =
                self.torque_per_a * (self.coulomb_a + self.viscous_a_per_n_per_s * speed);
            return magnitude.copysign(v);
        }
        let stribeck = (-speed * self.inv_stribeck_velocity).exp();
        let level =
            self.coulomb_a + self.stribeck_a * stribeck + self.viscous_a_per_n_per_s * speed;
        let e = if self.shared_exp {
            stribeck * stribeck
        } else {
            (-speed * self.two_over_smoothing).exp()
        };
        let magnitude = self.torque_per_a * level * ((1.0 - e) / (1.0 + e));
        magnitude.copysign(v)
    }
}

/// The force velocity (N/s) above which stribeck · e^(−|v|/v_s) < 2^−54 coulomb and e^(−2|v|/s) < 2^−54
/// (tanh = 1 in f64); infinite without a Coulomb level (nothing to hide the Stribeck term under).
fn exact_above_n_per_s(p: &FrictionParams) -> f64 {
    if p.coulomb_a == 0.0 {
        return f64::INFINITY;
    }
    let half_ulp = 54.0 * std::f64::consts::LN_2;
    let stribeck = if p.stribeck_a == 0.0 {
        0.0
    } else {
        p.stribeck_velocity_n_per_s * ((p.stribeck_a / p.coulomb_a).ln() + half_ulp)
    };
    stribeck.max(0.5 * p.smoothing_n_per_s * half_ulp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const KM: f64 = 0.0276;
    const KLG: f64 = 2.4e4 * 2.0e-3 / (2.0 * std::f64::consts::PI);

    proptest! {
        #[test]
        fn friction_opposes_motion_and_is_odd(w in -500.0f64..500.0) {
            let p = FrictionParams::default();
            let t = screw_friction_torque_nm(&p, KM, KLG, w);
            // Dissipative: the power it takes out, t·ω, is never negative.
            prop_assert!(t * w >= 0.0);
            prop_assert!((t + screw_friction_torque_nm(&p, KM, KLG, -w)).abs() < 1e-15);
        }
    }

    #[test]
    fn matches_62_away_from_zero_speed() {
        let p = FrictionParams::default();
        // At v = 20 N/s, (62) gives 2 (0.22 + 0.08 e^-10 + 0.0005·20) A; tanh(10) = 1 to 1e-8.
        let w = 20.0 / KLG;
        let expected_a = 2.0 * (0.22 + 0.08 * (-10.0f64).exp() + 0.0005 * 20.0);
        let t = screw_friction_torque_nm(&p, KM, KLG, w);
        assert!(
            (t / KM - expected_a).abs() < 1e-6,
            "{} vs {}",
            t / KM,
            expected_a
        );
        // Stribeck: near (but not at) rest the level is above the Coulomb level.
        let slow = screw_friction_torque_nm(&p, KM, KLG, 10.0 / KLG) / (10.0f64 / 2.0).tanh();
        let fast = screw_friction_torque_nm(&p, KM, KLG, 0.5 / KLG) / (0.5f64 / 2.0).tanh();
        assert!(fast > slow);
    }

    /// The tanh form of (62), written out, to check the folded constants and the shared exponential.
    fn tanh_form(p: &FrictionParams, w: f64) -> f64 {
        let v = KLG * w;
        let level = p.coulomb_a
            + p.stribeck_a * (-v.abs() / p.stribeck_velocity_n_per_s).exp()
            + p.viscous_a_per_n_per_s * v.abs();
        p.scale * KM * level * (v / p.smoothing_n_per_s).tanh()
    }

    proptest! {
        #[test]
        fn equals_the_tanh_form_with_and_without_the_shared_exp(
            w in -500.0f64..500.0,
            smoothing in prop_oneof![Just(2.0f64), 0.1f64..10.0],
        ) {
            let p = FrictionParams { smoothing_n_per_s: smoothing, ..FrictionParams::default() };
            let full = p.scale * KM * (p.coulomb_a + p.stribeck_a);
            let t = screw_friction_torque_nm(&p, KM, KLG, w);
            prop_assert!((t - tanh_form(&p, w)).abs() <= 4.0 * f64::EPSILON * full);
        }
    }

    #[test]
    fn skipping_the_exponentials_at_speed_changes_nothing() {
        let p = FrictionParams::default();
        let cut = exact_above_n_per_s(&p);
        // (62): 2 (ln(0.16 / 0.44) + 54 ln 2) ≈ 72.8 N/s.
        assert!(cut > 70.0 && cut < 75.0, "{cut}");
        for v in [cut * 0.999, cut * 1.001, 2.0 * cut, 1e4] {
            let w = v / KLG;
            assert_eq!(
                screw_friction_torque_nm(&p, KM, KLG, w),
                tanh_form(&p, w),
                "v = {v}"
            );
        }
        let no_coulomb = FrictionParams {
            coulomb_a: 0.0,
            ..p
        };
        assert_eq!(exact_above_n_per_s(&no_coulomb), f64::INFINITY);
    }

    #[test]
    fn scale_scales_and_zero_turns_it_off() {
        let p = FrictionParams::default();
        let half = FrictionParams { scale: 0.5, ..p };
        let off = FrictionParams { scale: 0.0, ..p };
        let w = 3.0;
        let full = screw_friction_torque_nm(&p, KM, KLG, w);
        assert!((screw_friction_torque_nm(&half, KM, KLG, w) - 0.5 * full).abs() < 1e-15);
        assert_eq!(screw_friction_torque_nm(&off, KM, KLG, w), 0.0);
    }
}
