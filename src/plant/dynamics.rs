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
}

impl Model {
    pub(crate) fn new(p: SeaParams) -> Self {
        let g = p.screw_gain_m_per_rad();
        Self {
            p,
            g,
            j: p.rotor_inertia_kg_m2(),
            klg: p.spring_stiffness_n_per_m * g,
        }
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
