//! The equations of motion, eqs (1)-(4) with the joint given its own dynamics, and one RK4 step.
//!
//! State: motor (= screw) angle θ and speed ω, joint angle q and speed q̇, actual drive current i.
//!   J ω̇    = k_m i − b_m ω − τ_f(ω) − G F          (1) + (2), θ_m = θ_screw
//!   F      = k_l (G θ − r q)                       (3) + (4)
//!   J_l q̈  = r F − b_l q̇ + τ_h(t, q, q̇)            (the spring pulls the joint toward larger q when F > 0)
//!   i̇      = (i_cmd − i) / τ_c                     (the drive's current loop)
//! With the joint `Fixed`, q ≡ 0 and q̇ ≡ 0.
//!
//! The current loop depends on nothing but the held command, so it is solved exactly,
//! i(t) = i_cmd + (i₀ − i_cmd) e^(−t/τ_c), and RK4 integrates the mechanics with that i(t) as an input: the
//! drive's fast lag (3.3e3 1/s) then neither costs sub-steps nor adds integration error.

use super::friction::ScrewFriction;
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

/// Longest sub-step, in units of the fastest time constant. RK4 is stable to 2.78 of them; at 1.25 (4 sub-steps
/// per ms with (62)'s friction) the force stays within 5e-3 N of an 80-sub-step run over a 0.2–30 Hz current
/// chirp, a twentieth of one ADC step (docs/performance.md).
const STIFF_STEP_LIMIT: f64 = 1.25;

/// The rates of the mechanical states (the current is advanced exactly, see the module comment).
#[derive(Clone, Copy, Debug)]
struct Rate {
    theta: f64,
    omega: f64,
    q: f64,
    dq: f64,
}

impl State {
    /// The mechanical states self + h · rate, with the current `current_a`.
    fn plus(&self, rate: &Rate, h: f64, current_a: f64) -> State {
        State {
            theta_rad: self.theta_rad + h * rate.theta,
            omega_rad_s: self.omega_rad_s + h * rate.omega,
            q_rad: self.q_rad + h * rate.q,
            dq_rad_s: self.dq_rad_s + h * rate.dq,
            current_a,
        }
    }
}

/// e^(−h/2τ_c) and e^(−h/τ_c) for one sub-step length h: the current's decay to the RK4 stage times.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct CurrentDecay {
    h: f64,
    half: f64,
    full: f64,
}

impl CurrentDecay {
    pub(crate) fn h(&self) -> f64 {
        self.h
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
    /// The fastest rate of the linearized mechanics RK4 integrates (1/s): sub-steps are kept at or below
    /// its inverse.
    pub fastest_rate_per_s: f64,
    friction: ScrewFriction,
    inv_j: f64,
    inv_link_inertia: f64,
    inv_current_time_constant: f64,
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
        let fastest_rate_per_s = [rotor_decay, rotor_oscillation, link_decay, link_oscillation]
            .into_iter()
            .fold(0.0, f64::max);
        Self {
            p,
            g,
            j,
            fastest_rate_per_s,
            friction: ScrewFriction::new(f, p.torque_constant_nm_per_a, klg),
            inv_j: 1.0 / j,
            inv_link_inertia: 1.0 / link.inertia_kg_m2,
            inv_current_time_constant: 1.0 / p.drive.current_time_constant_s,
        }
    }

    /// Sub-steps for one period of `dt`: the configured count, more if that is needed to keep every
    /// sub-step within `STIFF_STEP_LIMIT` times the fastest time constant.
    pub(crate) fn substeps_for(&self, dt: f64) -> u32 {
        // The float-to-int cast saturates; `dt` was checked finite and positive by the caller.
        let needed = (dt * self.fastest_rate_per_s / STIFF_STEP_LIMIT).ceil() as u32;
        self.p.substeps.max(needed)
    }

    /// The current's decay factors for sub-steps of length `h`.
    pub(crate) fn current_decay(&self, h: f64) -> CurrentDecay {
        let x = h * self.inv_current_time_constant;
        CurrentDecay {
            h,
            half: (-0.5 * x).exp(),
            full: (-x).exp(),
        }
    }

    pub(crate) fn spring_deflection_m(&self, x: &State) -> f64 {
        self.g * x.theta_rad - self.p.joint_radius_m * x.q_rad
    }

    pub(crate) fn friction_torque_nm(&self, omega_rad_s: f64) -> f64 {
        self.friction.torque_nm(omega_rad_s)
    }

    fn rate(&self, human: &Human, t_s: f64, x: &State) -> Rate {
        let p = &self.p;
        let force = p.spring_stiffness_n_per_m * self.spring_deflection_m(x);
        let motor_torque = p.torque_constant_nm_per_a * x.current_a
            - p.motor_damping_nm_s_per_rad * x.omega_rad_s
            - self.friction.torque_nm(x.omega_rad_s)
            - self.g * force;
        let (dq, ddq) = if human.is_fixed() {
            (0.0, 0.0)
        } else {
            let joint_torque = p.joint_radius_m * force - p.link.damping_nm_s_per_rad * x.dq_rad_s
                + human.torque_nm(&p.human, t_s, x.q_rad, x.dq_rad_s);
            (x.dq_rad_s, joint_torque * self.inv_link_inertia)
        };
        Rate {
            theta: x.omega_rad_s,
            omega: motor_torque * self.inv_j,
            q: dq,
            dq: ddq,
        }
    }

    /// One classical RK4 step of length `decay.h` from t with the command held; the current is exact.
    pub(crate) fn rk4(
        &self,
        human: &Human,
        t_s: f64,
        x: &State,
        current_cmd_a: f64,
        decay: &CurrentDecay,
    ) -> State {
        let h = decay.h;
        let gap = x.current_a - current_cmd_a;
        let i_mid = current_cmd_a + gap * decay.half;
        let i_end = current_cmd_a + gap * decay.full;
        let k1 = self.rate(human, t_s, x);
        let k2 = self.rate(human, t_s + 0.5 * h, &x.plus(&k1, 0.5 * h, i_mid));
        let k3 = self.rate(human, t_s + 0.5 * h, &x.plus(&k2, 0.5 * h, i_mid));
        let k4 = self.rate(human, t_s + h, &x.plus(&k3, h, i_end));
        let sum = Rate {
            theta: k1.theta + 2.0 * (k2.theta + k3.theta) + k4.theta,
            omega: k1.omega + 2.0 * (k2.omega + k3.omega) + k4.omega,
            q: k1.q + 2.0 * (k2.q + k3.q) + k4.q,
            dq: k1.dq + 2.0 * (k2.dq + k3.dq) + k4.dq,
        };
        x.plus(&sum, h / 6.0, i_end)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::HumanMotion;

    #[test]
    fn sub_steps_stay_within_the_fastest_time_constant() {
        let m = Model::new(SeaParams::default());
        // Friction's slope at rest (≈ 4.9e3 1/s) is the stiffest mode RK4 sees (the current is exact).
        assert!(m.fastest_rate_per_s > 4.0e3 && m.fastest_rate_per_s < 6.0e3);
        assert_eq!(m.substeps_for(1e-3), 4);
        let n = m.substeps_for(0.05);
        assert!(0.05 / f64::from(n) * m.fastest_rate_per_s <= STIFF_STEP_LIMIT);
        let mut p = SeaParams::default();
        p.friction.smoothing_n_per_s = 0.02;
        let stiff = Model::new(p);
        let n = stiff.substeps_for(1e-3);
        assert!(n > 300 && 1e-3 / f64::from(n) * stiff.fastest_rate_per_s <= STIFF_STEP_LIMIT);
        // A faster drive needs no more sub-steps: its lag is solved exactly.
        p.friction.scale = 0.0;
        p.drive.current_time_constant_s = 1e-5;
        assert_eq!(Model::new(p).substeps_for(1e-3), 4);
    }

    #[test]
    fn the_current_follows_its_exact_exponential_even_in_one_long_sub_step() {
        let p = SeaParams::default();
        let m = Model::new(p);
        let tau = p.drive.current_time_constant_s;
        let x = State {
            current_a: -1.0,
            ..State::default()
        };
        let h = 3.0 * tau;
        let next = m.rk4(
            &Human::new(HumanMotion::Fixed, 0.0, 0.0),
            0.0,
            &x,
            2.0,
            &m.current_decay(h),
        );
        let exact = 2.0 - 3.0 * (-3.0f64).exp();
        assert!((next.current_a - exact).abs() < 1e-15, "{}", next.current_a);
    }
}
