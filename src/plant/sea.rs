//! `Sea`: the plant a simulation steps. Holds the state, the human and the sensor noise; no clock, no IO,
//! no allocation after `new`.

use super::dynamics::{CurrentDecay, Model, State};
use super::human::{Human, HumanMotion};
use super::noise::GaussianNoise;
use super::params::{PlantError, SeaParams};
use super::sensors::{SensorParams, SensorSample, adc_from_lsb};

/// The truth at one instant, for experiments' metrics (a controller must only see `SensorSample`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlantState {
    pub t_s: f64,
    /// Spring force F = k_l (G θ − r q) (N).
    pub force_n: f64,
    pub spring_deflection_m: f64,
    pub motor_angle_rad: f64,
    pub motor_speed_rad_s: f64,
    pub joint_angle_rad: f64,
    pub joint_speed_rad_s: f64,
    /// Actual motor current after the drive's lag (A).
    pub current_a: f64,
    /// Screw friction torque, signed like the motor speed it opposes (Nm).
    pub friction_torque_nm: f64,
    /// Torque of the human's hand on the joint (Nm); 0 when released, free or fixed.
    pub human_torque_nm: f64,
}

/// The physical SEA: motor, ball screw with friction, linear spring, drive current loop, link, human, sensors.
#[derive(Clone, Debug)]
pub struct Sea {
    model: Model,
    sensors: SensorParams,
    human: Human,
    noise: GaussianNoise,
    x: State,
    t_s: f64,
    /// The current's decay over the last sub-step length used (the period rarely changes).
    decay: CurrentDecay,
}

impl Sea {
    /// A plant at rest at t = 0 (all angles, speeds and the current zero).
    ///
    /// # Panics
    /// If `params` or `sensors` fail validation; use [`Sea::try_new`] for parameters that come from outside.
    pub fn new(params: SeaParams, sensors: SensorParams, human: HumanMotion, seed: u64) -> Self {
        match Self::try_new(params, sensors, human, seed) {
            Ok(sea) => sea,
            Err(e) => panic!("Sea::new with invalid parameters: {e}"),
        }
    }

    /// Like `new`, but returns the validation error instead of panicking.
    pub fn try_new(
        params: SeaParams,
        sensors: SensorParams,
        human: HumanMotion,
        seed: u64,
    ) -> Result<Self, PlantError> {
        params.validate()?;
        sensors.validate()?;
        human.validate()?;
        let model = Model::new(params);
        let decay = model.current_decay(1e-3 / f64::from(model.substeps_for(1e-3)));
        Ok(Self {
            model,
            sensors,
            human: Human::new(human, 0.0, 0.0),
            noise: GaussianNoise::new(seed),
            x: State::default(),
            t_s: 0.0,
            decay,
        })
    }

    /// Advances by `dt` seconds with `current_cmd_a` held (zero-order hold), in `params.substeps` RK4 steps
    /// (more when `dt` is so long that a sub-step would exceed the plant's fastest time constant).
    /// The drive clamps the command to its current limit and treats a non-finite command as zero; a `dt`
    /// that is not finite and positive leaves the plant as it is.
    pub fn step(&mut self, current_cmd_a: f64, dt: f64) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let limit = self.model.p.drive.current_limit_a;
        let cmd = if current_cmd_a.is_finite() {
            current_cmd_a.clamp(-limit, limit)
        } else {
            0.0
        };
        let n = self.model.substeps_for(dt);
        let h = dt / f64::from(n);
        if self.decay.h() != h {
            self.decay = self.model.current_decay(h);
        }
        for k in 0..n {
            let t = self.t_s + f64::from(k) * h;
            self.human.begin_substep(t, self.x.q_rad);
            self.x = self.model.rk4(&self.human, t, &self.x, cmd, &self.decay);
        }
        self.t_s += dt;
    }

    /// What the sensor board reads now: encoder counts, noisy 12-bit spring and joint potentiometers.
    pub fn sample(&mut self) -> SensorSample {
        let s = &self.sensors;
        let spring_lsb = s.spring_pot_offset_lsb
            + self.model.spring_deflection_m(&self.x) / s.spring_pot_m_per_lsb
            + s.adc_noise_lsb * self.noise.standard_normal();
        let joint_lsb = s.joint_pot_offset_lsb
            + self.x.q_rad / s.joint_pot_rad_per_lsb
            + s.joint_pot_noise_lsb * self.noise.standard_normal();
        SensorSample {
            encoder_counts: s.counts_from_motor_angle(self.x.theta_rad),
            spring_adc: adc_from_lsb(spring_lsb),
            joint_adc: adc_from_lsb(joint_lsb),
        }
    }

    /// The true state now.
    pub fn state(&self) -> PlantState {
        let x = &self.x;
        let deflection = self.model.spring_deflection_m(x);
        PlantState {
            t_s: self.t_s,
            force_n: self.model.p.spring_stiffness_n_per_m * deflection,
            spring_deflection_m: deflection,
            motor_angle_rad: x.theta_rad,
            motor_speed_rad_s: x.omega_rad_s,
            joint_angle_rad: x.q_rad,
            joint_speed_rad_s: x.dq_rad_s,
            current_a: x.current_a,
            friction_torque_nm: self.model.friction_torque_nm(x.omega_rad_s),
            human_torque_nm: if self.human.is_fixed() {
                0.0
            } else {
                self.human
                    .torque_nm(&self.model.p.human, self.t_s, x.q_rad, x.dq_rad_s)
            },
        }
    }

    /// Kinetic energy of rotor and link plus the spring's potential energy (J).
    pub fn stored_energy_j(&self) -> f64 {
        let x = &self.x;
        let p = &self.model.p;
        let deflection = self.model.spring_deflection_m(x);
        0.5 * self.model.j * x.omega_rad_s * x.omega_rad_s
            + 0.5 * p.link.inertia_kg_m2 * x.dq_rad_s * x.dq_rad_s
            + 0.5 * p.spring_stiffness_n_per_m * deflection * deflection
    }

    pub fn params(&self) -> &SeaParams {
        &self.model.p
    }

    pub fn sensor_params(&self) -> &SensorParams {
        &self.sensors
    }

    pub fn human(&self) -> HumanMotion {
        self.human.motion()
    }

    /// Starts a new human motion now (its trajectory begins at the current time). Switching to `Fixed`
    /// clamps the joint at q = 0 at once. A motion that fails `HumanMotion::validate` never injects NaN: the
    /// hand lets go wherever its target is not finite.
    pub fn set_human(&mut self, human: HumanMotion) {
        if matches!(human, HumanMotion::Fixed) {
            self.x.q_rad = 0.0;
            self.x.dq_rad_s = 0.0;
        }
        self.human = Human::new(human, self.t_s, self.x.q_rad);
    }
}
