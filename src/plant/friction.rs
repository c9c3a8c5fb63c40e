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
    if p.scale == 0.0 {
        return 0.0;
    }
    let v = force_velocity_per_rad_s * screw_speed_rad_s;
    let level = p.coulomb_a
        + p.stribeck_a * (-v.abs() / p.stribeck_velocity_n_per_s).exp()
        + p.viscous_a_per_n_per_s * v.abs();
    p.scale * torque_constant_nm_per_a * level * (v / p.smoothing_n_per_s).tanh()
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
