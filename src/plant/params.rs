//! Physical parameters of the SEA (Table 1 of the paper plus the parts the paper does not give) and their
//! validation. Plain data: the TOML layer converts into these and calls `validate` before anything runs.

use std::f64::consts::PI;

/// A parameter is out of its physical range; `field` names it the way it is spelled in the struct.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PlantError {
    #[error("plant parameter `{field}` = {value} is invalid: must be {requirement}")]
    InvalidParam {
        field: &'static str,
        value: f64,
        requirement: &'static str,
    },
}

/// Screw friction shaped like eq (62), written in amps of motor current against the force velocity
/// v = k_l G ω_screw (N/s), the way the paper identified it with the joint held:
/// `i_f(v) = scale · (coulomb + stribeck · exp(−|v|/stribeck_velocity) + viscous · |v|) · tanh(v / smoothing)`.
/// The torque at the screw is k_m · i_f. (62) uses sat(v/2); tanh(v/2) has the same slope at zero and is smooth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrictionParams {
    /// Overall scale: 1.0 is (62), 0.0 turns friction off.
    pub scale: f64,
    /// Coulomb level (A): 2 × 0.22 in (62).
    pub coulomb_a: f64,
    /// Extra static (Stribeck) level at rest (A): 2 × 0.08 in (62).
    pub stribeck_a: f64,
    /// Force velocity over which the Stribeck part decays (N/s): 2 in (62).
    pub stribeck_velocity_n_per_s: f64,
    /// Viscous part (A per N/s): 2 × 0.0005 in (62).
    pub viscous_a_per_n_per_s: f64,
    /// Force velocity of the smooth sign (N/s): 2 matches the slope of sat(v/2) at zero.
    pub smoothing_n_per_s: f64,
}

impl Default for FrictionParams {
    fn default() -> Self {
        Self {
            scale: 1.0,
            coulomb_a: 0.44,
            stribeck_a: 0.16,
            stribeck_velocity_n_per_s: 2.0,
            viscous_a_per_n_per_s: 0.001,
            smoothing_n_per_s: 2.0,
        }
    }
}

/// The drive's current loop: a first-order lag toward the commanded current, which it clamps to the limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveParams {
    /// Closed current-loop time constant (s).
    pub current_time_constant_s: f64,
    /// Current limit (A), symmetric.
    pub current_limit_a: f64,
}

impl Default for DriveParams {
    fn default() -> Self {
        Self {
            current_time_constant_s: 3.0e-4,
            current_limit_a: 5.0,
        }
    }
}

/// The robot link the cables drive (not in Table 1; plausible values for a small arm, no gravity).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkParams {
    /// Link inertia about the joint (kg m²).
    pub inertia_kg_m2: f64,
    /// Joint viscous damping (Nm s/rad).
    pub damping_nm_s_per_rad: f64,
}

impl Default for LinkParams {
    fn default() -> Self {
        Self {
            inertia_kg_m2: 0.03,
            damping_nm_s_per_rad: 0.1,
        }
    }
}

/// The human's arm as an impedance toward the target trajectory of the chosen `HumanMotion`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HumanParams {
    /// Stiffness toward the target angle (Nm/rad).
    pub stiffness_nm_per_rad: f64,
    /// Damping toward the target angular speed (Nm s/rad).
    pub damping_nm_s_per_rad: f64,
}

impl Default for HumanParams {
    fn default() -> Self {
        Self {
            stiffness_nm_per_rad: 20.0,
            damping_nm_s_per_rad: 1.0,
        }
    }
}

/// Everything the plant's dynamics need. `Default` is Table 1 with b_m from the identified model (61).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeaParams {
    /// J_m (kg m²).
    pub motor_inertia_kg_m2: f64,
    /// J_screw (kg m²).
    pub screw_inertia_kg_m2: f64,
    /// Ball-screw pitch p (m per revolution).
    pub screw_pitch_m: f64,
    /// k_l, linear spring stiffness (N/m).
    pub spring_stiffness_n_per_m: f64,
    /// r, joint radius the cables wrap (m).
    pub joint_radius_m: f64,
    /// b_m, motor viscous damping (Nm s/rad): a1 · J from (61).
    pub motor_damping_nm_s_per_rad: f64,
    /// k_m, motor torque constant (Nm/A).
    pub torque_constant_nm_per_a: f64,
    pub friction: FrictionParams,
    pub drive: DriveParams,
    pub link: LinkParams,
    pub human: HumanParams,
    /// RK4 sub-steps inside each `Sea::step` (a minimum: a long `dt` gets more, see `Sea::step`).
    pub substeps: u32,
}

impl Default for SeaParams {
    fn default() -> Self {
        Self {
            motor_inertia_kg_m2: 5.517e-6,
            screw_inertia_kg_m2: 7.406e-6,
            screw_pitch_m: 2.0e-3,
            spring_stiffness_n_per_m: 2.4e4,
            joint_radius_m: 0.05,
            motor_damping_nm_s_per_rad: 1.0e-4,
            torque_constant_nm_per_a: 0.0276,
            friction: FrictionParams::default(),
            drive: DriveParams::default(),
            link: LinkParams::default(),
            human: HumanParams::default(),
            substeps: 4,
        }
    }
}

impl SeaParams {
    /// G = p / 2π: screw travel per motor radian (m/rad).
    pub fn screw_gain_m_per_rad(&self) -> f64 {
        self.screw_pitch_m / (2.0 * PI)
    }

    /// J = J_m + J_screw (kg m²).
    pub fn rotor_inertia_kg_m2(&self) -> f64 {
        self.motor_inertia_kg_m2 + self.screw_inertia_kg_m2
    }

    /// b of the force model b / (s² + a1 s + a2) with the joint held: G k_l / J (N/s² per Nm).
    pub fn force_model_b(&self) -> f64 {
        self.screw_gain_m_per_rad() * self.spring_stiffness_n_per_m / self.rotor_inertia_kg_m2()
    }

    /// a1 = b_m / J (1/s).
    pub fn force_model_a1(&self) -> f64 {
        self.motor_damping_nm_s_per_rad / self.rotor_inertia_kg_m2()
    }

    /// a2 = G² k_l / J (1/s²).
    pub fn force_model_a2(&self) -> f64 {
        let g = self.screw_gain_m_per_rad();
        g * g * self.spring_stiffness_n_per_m / self.rotor_inertia_kg_m2()
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), PlantError> {
        positive("motor_inertia_kg_m2", self.motor_inertia_kg_m2)?;
        non_negative("screw_inertia_kg_m2", self.screw_inertia_kg_m2)?;
        positive("screw_pitch_m", self.screw_pitch_m)?;
        positive("spring_stiffness_n_per_m", self.spring_stiffness_n_per_m)?;
        positive("joint_radius_m", self.joint_radius_m)?;
        non_negative(
            "motor_damping_nm_s_per_rad",
            self.motor_damping_nm_s_per_rad,
        )?;
        positive("torque_constant_nm_per_a", self.torque_constant_nm_per_a)?;
        let f = &self.friction;
        non_negative("friction.scale", f.scale)?;
        non_negative("friction.coulomb_a", f.coulomb_a)?;
        non_negative("friction.stribeck_a", f.stribeck_a)?;
        positive(
            "friction.stribeck_velocity_n_per_s",
            f.stribeck_velocity_n_per_s,
        )?;
        non_negative("friction.viscous_a_per_n_per_s", f.viscous_a_per_n_per_s)?;
        positive("friction.smoothing_n_per_s", f.smoothing_n_per_s)?;
        positive(
            "drive.current_time_constant_s",
            self.drive.current_time_constant_s,
        )?;
        positive("drive.current_limit_a", self.drive.current_limit_a)?;
        positive("link.inertia_kg_m2", self.link.inertia_kg_m2)?;
        non_negative("link.damping_nm_s_per_rad", self.link.damping_nm_s_per_rad)?;
        non_negative(
            "human.stiffness_nm_per_rad",
            self.human.stiffness_nm_per_rad,
        )?;
        non_negative(
            "human.damping_nm_s_per_rad",
            self.human.damping_nm_s_per_rad,
        )?;
        if self.substeps == 0 {
            return Err(PlantError::InvalidParam {
                field: "substeps",
                value: 0.0,
                requirement: "at least 1",
            });
        }
        Ok(())
    }
}

pub(crate) fn positive(field: &'static str, value: f64) -> Result<(), PlantError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PlantError::InvalidParam {
            field,
            value,
            requirement: "finite and > 0",
        })
    }
}

pub(crate) fn non_negative(field: &'static str, value: f64) -> Result<(), PlantError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(PlantError::InvalidParam {
            field,
            value,
            requirement: "finite and >= 0",
        })
    }
}

pub(crate) fn finite(field: &'static str, value: f64) -> Result<(), PlantError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(PlantError::InvalidParam {
            field,
            value,
            requirement: "finite",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_reproduce_the_identified_model_61() {
        let p = SeaParams::default();
        assert!((p.force_model_b() / 5.915e5 - 1.0).abs() < 0.01);
        assert!((p.force_model_a2() / 188.36 - 1.0).abs() < 0.01);
        assert!((p.force_model_a1() / 7.738 - 1.0).abs() < 0.01);
        assert_eq!(p.validate(), Ok(()));
    }

    #[test]
    fn validate_names_the_bad_field() {
        let mut p = SeaParams::default();
        p.link.inertia_kg_m2 = 0.0;
        match p.validate() {
            Err(PlantError::InvalidParam { field, .. }) => assert_eq!(field, "link.inertia_kg_m2"),
            other => panic!("expected an invalid link inertia, got {other:?}"),
        }
        let mut p = SeaParams::default();
        p.friction.scale = f64::NAN;
        match p.validate() {
            Err(PlantError::InvalidParam { field, .. }) => assert_eq!(field, "friction.scale"),
            other => panic!("expected an invalid friction scale, got {other:?}"),
        }
        let p = SeaParams {
            substeps: 0,
            ..SeaParams::default()
        };
        assert!(matches!(
            p.validate(),
            Err(PlantError::InvalidParam {
                field: "substeps",
                ..
            })
        ));
    }
}
