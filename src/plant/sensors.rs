//! What the sensor board reports: the spring potentiometer and the joint potentiometer through 12-bit ADCs,
//! and the ball-screw quadrature encoder. Conversions both ways, so the controller side decodes exactly what
//! the plant side encodes.

use std::f64::consts::PI;

use super::params::{PlantError, finite, non_negative, positive};

/// Largest reading of a 12-bit ADC.
pub const ADC_MAX: u16 = 4095;

/// Raw readings at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SensorSample {
    /// Ball-screw encoder, quadrature counts since power-up.
    pub encoder_counts: i32,
    /// Spring-deflection potentiometer, 12-bit.
    pub spring_adc: u16,
    /// Joint potentiometer, 12-bit.
    pub joint_adc: u16,
}

/// Scales, offsets and noise of the sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorParams {
    /// Spring deflection per ADC step (m/LSB).
    pub spring_pot_m_per_lsb: f64,
    /// Reading at zero deflection (LSB).
    pub spring_pot_offset_lsb: f64,
    /// Standard deviation of the spring ADC's noise (LSB).
    pub adc_noise_lsb: f64,
    /// Encoder counts per screw revolution (lines × 4).
    pub encoder_counts_per_rev: u32,
    /// Joint angle per ADC step (rad/LSB).
    pub joint_pot_rad_per_lsb: f64,
    /// Reading at q = 0 (LSB).
    pub joint_pot_offset_lsb: f64,
    /// Standard deviation of the joint ADC's noise (LSB).
    pub joint_pot_noise_lsb: f64,
}

impl Default for SensorParams {
    /// ±8 mm of spring stroke (±192 N at 2.4e4 N/m) and ±90° of joint over the 4096 steps; 2048-line encoder.
    fn default() -> Self {
        Self {
            spring_pot_m_per_lsb: 0.016 / 4096.0,
            spring_pot_offset_lsb: 2048.0,
            adc_noise_lsb: 0.5,
            encoder_counts_per_rev: 2048 * 4,
            joint_pot_rad_per_lsb: PI / 4096.0,
            joint_pot_offset_lsb: 2048.0,
            joint_pot_noise_lsb: 0.5,
        }
    }
}

impl SensorParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), PlantError> {
        positive("spring_pot_m_per_lsb", self.spring_pot_m_per_lsb)?;
        finite("spring_pot_offset_lsb", self.spring_pot_offset_lsb)?;
        non_negative("adc_noise_lsb", self.adc_noise_lsb)?;
        positive(
            "encoder_counts_per_rev",
            f64::from(self.encoder_counts_per_rev),
        )?;
        positive("joint_pot_rad_per_lsb", self.joint_pot_rad_per_lsb)?;
        finite("joint_pot_offset_lsb", self.joint_pot_offset_lsb)?;
        non_negative("joint_pot_noise_lsb", self.joint_pot_noise_lsb)
    }

    /// Spring force (N) from a spring-pot reading, for a spring of stiffness `k_l` (N/m).
    pub fn force_from_adc(&self, adc: u16, k_l: f64) -> f64 {
        k_l * (f64::from(adc) - self.spring_pot_offset_lsb) * self.spring_pot_m_per_lsb
    }

    /// Joint angle (rad) from a joint-pot reading.
    pub fn joint_angle_from_adc(&self, adc: u16) -> f64 {
        (f64::from(adc) - self.joint_pot_offset_lsb) * self.joint_pot_rad_per_lsb
    }

    /// Motor (= screw) angle (rad) from encoder counts.
    pub fn motor_angle_from_counts(&self, counts: i32) -> f64 {
        f64::from(counts) * 2.0 * PI / f64::from(self.encoder_counts_per_rev)
    }

    /// Noise-free spring-pot reading of a deflection (m), saturating at the ADC's ends.
    pub fn spring_adc_from_deflection(&self, deflection_m: f64) -> u16 {
        adc_from_lsb(self.spring_pot_offset_lsb + deflection_m / self.spring_pot_m_per_lsb)
    }

    /// Noise-free joint-pot reading of an angle (rad), saturating at the ADC's ends.
    pub fn joint_adc_from_angle(&self, q_rad: f64) -> u16 {
        adc_from_lsb(self.joint_pot_offset_lsb + q_rad / self.joint_pot_rad_per_lsb)
    }

    /// Encoder counts of a motor angle (rad): the count of the last edge passed (floor), saturating in i32.
    pub fn counts_from_motor_angle(&self, theta_rad: f64) -> i32 {
        // `as` saturates at the i32 range and maps NaN to 0.
        (theta_rad * f64::from(self.encoder_counts_per_rev) / (2.0 * PI)).floor() as i32
    }
}

/// Rounds an analog value in LSB to the nearest code, clamped to 0..=ADC_MAX (NaN reads 0).
pub(crate) fn adc_from_lsb(lsb: f64) -> u16 {
    lsb.round().clamp(0.0, f64::from(ADC_MAX)) as u16
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const K_L: f64 = 2.4e4;

    proptest! {
        #[test]
        fn spring_pot_round_trips_within_half_a_step(dl in -0.0079f64..0.0079) {
            let s = SensorParams::default();
            let f = s.force_from_adc(s.spring_adc_from_deflection(dl), K_L);
            prop_assert!((f - K_L * dl).abs() <= 0.5 * K_L * s.spring_pot_m_per_lsb + 1e-9);
        }

        #[test]
        fn joint_pot_round_trips_within_half_a_step(q in -1.5f64..1.5) {
            let s = SensorParams::default();
            let back = s.joint_angle_from_adc(s.joint_adc_from_angle(q));
            prop_assert!((back - q).abs() <= 0.5 * s.joint_pot_rad_per_lsb + 1e-12);
        }

        #[test]
        fn encoder_round_trips_within_one_count_and_never_reads_ahead(theta in -1.0e4f64..1.0e4) {
            let s = SensorParams::default();
            let back = s.motor_angle_from_counts(s.counts_from_motor_angle(theta));
            let count = 2.0 * PI / f64::from(s.encoder_counts_per_rev);
            prop_assert!(back <= theta + 1e-9 && theta - back < count + 1e-9);
        }

        #[test]
        fn adc_saturates_instead_of_wrapping(lsb in -1.0e9f64..1.0e9) {
            let code = adc_from_lsb(lsb);
            prop_assert!(code <= ADC_MAX);
            if lsb < 0.0 { prop_assert_eq!(code, 0); }
            if lsb > 4095.5 { prop_assert_eq!(code, ADC_MAX); }
        }
    }

    #[test]
    fn default_stroke_covers_plus_minus_190_newtons() {
        let s = SensorParams::default();
        assert!(s.force_from_adc(0, K_L) < -190.0);
        assert!(s.force_from_adc(ADC_MAX, K_L) > 190.0);
        assert_eq!(s.force_from_adc(2048, K_L), 0.0);
        assert!(s.joint_angle_from_adc(ADC_MAX) > 1.5 && s.joint_angle_from_adc(0) < -1.5);
        assert_eq!(adc_from_lsb(f64::NAN), 0);
        assert_eq!(s.counts_from_motor_angle(f64::INFINITY), i32::MAX);
    }

    #[test]
    fn validate_names_the_bad_field() {
        let s = SensorParams {
            encoder_counts_per_rev: 0,
            ..SensorParams::default()
        };
        assert!(matches!(
            s.validate(),
            Err(PlantError::InvalidParam {
                field: "encoder_counts_per_rev",
                ..
            })
        ));
        assert_eq!(SensorParams::default().validate(), Ok(()));
    }
}
