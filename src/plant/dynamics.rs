//! The equations of motion, eqs (1)-(4) with the joint given its own dynamics, and one RK4 step.
//!
//! State: motor (= screw) angle θ and speed ω, joint angle q and speed q̇, actual drive current i.
//!   J ω̇    = k_m i − b_m ω − τ_f(ω) − G F          (1) + (2), θ_m = θ_screw
//!   F      = k_l (G θ − r q)                       (3) + (4)
//!   J_l q̈  = r F − b_l q̇ + τ_h(t, q, q̇)            (the spring pulls the joint toward larger q when F > 0)
//!   i̇      = (i_cmd − i) / τ_c                     (the drive's current loop)
//! With the joint `Fixed`, q ≡ 0 and q̇ ≡ 0.

use super::friction::screw_friction_torque_nm;
use super::human::Human;
use super::params::SeaParams;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct State {
    pub theta_rad: f64,
    pub omega_rad_s: f64,
    pub q_rad: f64,
    pub dq_rad_s: f64,
    pub current_a: f64,
}

impl State {
    /// self + h · rate
    fn plus(&self, rate: &State, h: f64) -> State {
        State {
            theta_rad: self.theta_rad + h * rate.theta_rad,
            omega_rad_s: self.omega_rad_s + h * rate.omega_rad_s,
            q_rad: self.q_rad + h * rate.q_rad,
            dq_rad_s: self.dq_rad_s + h * rate.dq_rad_s,
            current_a: self.current_a + h * rate.current_a,
        }
    }
}

/// The parameters with the derived constants the right-hand side uses, computed once.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Model {
    pub p: SeaParams,
    /// G = p / 2π (m/rad).
    pub g: f64,
    /// J = J_m + J_screw (kg m²).
    pub j: f64,
    /// k_l G: force velocity per screw speed (N/s per rad/s), the abscissa of (62).
    pub klg: f64,
    /// The fastest rate of the linearized dynamics (1/s): RK4 sub-steps are kept at or below its inverse.
    pub fastest_rate_per_s: f64,
}

impl Model {
    pub(crate) fn new(p: SeaParams) -> Self {
        let g = p.screw_gain_m_per_rad();
        let j = p.rotor_inertia_kg_m2();
        let klg = p.spring_stiffness_n_per_m * g;
        let f = &p.friction;
        // Slope of the friction torque at rest, the stiffest part of the rotor's equation.
        let friction_slope =
            f.scale * p.torque_constant_nm_per_a * (f.coulomb_a + f.stribeck_a) * klg
                / f.smoothing_n_per_s;
        let rotor_decay = (p.motor_damping_nm_s_per_rad + friction_slope) / j;
        let rotor_oscillation = (g * g * p.spring_stiffness_n_per_m / j).sqrt();
        let link = &p.link;
        let r = p.joint_radius_m;
        let link_decay =
            (link.damping_nm_s_per_rad + p.human.damping_nm_s_per_rad) / link.inertia_kg_m2;
        let link_oscillation = ((p.spring_stiffness_n_per_m * r * r
            + p.human.stiffness_nm_per_rad)
            / link.inertia_kg_m2)
            .sqrt();
        let fastest_rate_per_s = [
            1.0 / p.drive.current_time_constant_s,
            rotor_decay,
            rotor_oscillation,
            link_decay,
            link_oscillation,
        ]
        .into_iter()
        .fold(0.0, f64::max);
        Self {
            p,
            g,
            j,
            klg,
            fastest_rate_per_s,
        }
    }

    /// Sub-steps for one period of `dt`: the configured count, more if that is needed to keep every
    /// sub-step within the fastest time constant (RK4 is stable to about 2.8 of them, accurate within 1).
    pub(crate) fn substeps_for(&self, dt: f64) -> u32 {
        // The float-to-int cast saturates; `dt` was checked finite and positive by the caller.
        let needed = (dt * self.fastest_rate_per_s).ceil() as u32;
        self.p.substeps.max(needed)
    }

    pub(crate) fn spring_deflection_m(&self, x: &State) -> f64 {
        self.g * x.theta_rad - self.p.joint_radius_m * x.q_rad
    }

    pub(crate) fn friction_torque_nm(&self, omega_rad_s: f64) -> f64 {
        screw_friction_torque_nm(
            &self.p.friction,
            self.p.torque_constant_nm_per_a,
            self.klg,
            omega_rad_s,
        )
    }

    fn rate(&self, human: &Human, t_s: f64, x: &State, current_cmd_a: f64) -> State {
        let p = &self.p;
        let force = p.spring_stiffness_n_per_m * self.spring_deflection_m(x);
        let motor_torque = p.torque_constant_nm_per_a * x.current_a
            - p.motor_damping_nm_s_per_rad * x.omega_rad_s
            - self.friction_torque_nm(x.omega_rad_s)
            - self.g * force;
        let (dq, ddq) = if human.is_fixed() {
            (0.0, 0.0)
        } else {
            let joint_torque = p.joint_radius_m * force - p.link.damping_nm_s_per_rad * x.dq_rad_s
                + human.torque_nm(&p.human, t_s, x.q_rad, x.dq_rad_s);
            (x.dq_rad_s, joint_torque / p.link.inertia_kg_m2)
        };
        State {
            theta_rad: x.omega_rad_s,
            omega_rad_s: motor_torque / self.j,
            q_rad: dq,
            dq_rad_s: ddq,
            current_a: (current_cmd_a - x.current_a) / p.drive.current_time_constant_s,
        }
    }

    /// One classical RK4 step of length h from t with the command held.
    pub(crate) fn rk4(
        &self,
        human: &Human,
        t_s: f64,
        x: &State,
        current_cmd_a: f64,
        h: f64,
    ) -> State {
        let k1 = self.rate(human, t_s, x, current_cmd_a);
        let k2 = self.rate(human, t_s + 0.5 * h, &x.plus(&k1, 0.5 * h), current_cmd_a);
        let k3 = self.rate(human, t_s + 0.5 * h, &x.plus(&k2, 0.5 * h), current_cmd_a);
        let k4 = self.rate(human, t_s + h, &x.plus(&k3, h), current_cmd_a);
        let mut next = x.plus(&k1, h / 6.0);
        next = next.plus(&k2, h / 3.0);
        next = next.plus(&k3, h / 3.0);
        next.plus(&k4, h / 6.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sub_steps_stay_within_the_fastest_time_constant() {
        let m = Model::new(SeaParams::default());
        // Friction's slope at rest (≈ 4.9e3 1/s) is faster than the drive's current loop (3.3e3 1/s).
        assert!(m.fastest_rate_per_s > 4.0e3 && m.fastest_rate_per_s < 6.0e3);
        assert_eq!(m.substeps_for(1e-3), 10);
        let n = m.substeps_for(0.05);
        assert!(0.05 / f64::from(n) * m.fastest_rate_per_s <= 1.0);
        let mut p = SeaParams::default();
        p.friction.scale = 0.0;
        p.drive.current_time_constant_s = 1e-5;
        assert_eq!(Model::new(p).substeps_for(1e-3), 100);
    }
}
