//! The closed loop every experiment runs: the physical plant sampled through its sensors, a controller, and
//! one control period of delay between computing a command and the drive applying it (as in the real loop,
//! where the command computed after SYNC k is applied at SYNC k+1). Metrics use the measured force (the
//! spring potentiometer the controller reads), as the paper's did; the true force is kept for the figures
//! and the robustness experiment. Every trace also yields the command's smoothness: its total variation per
//! second and the share of cycles at the torque limit.

use crate::control::{
    ControlFault, Controller, ControllerKind, DobcParams, EesoParams, ForceController, Gains,
    JointState, K_M_NM_PER_A, LesoParams, Mode, PidFcParams, PrefilterParams, SetpointFilter,
};
use crate::plant::{HumanMotion, PlantError, Sea, SeaParams, SensorParams};

/// Control period of every experiment (s).
pub const DT: f64 = 1e-3;

/// Bandwidth (rad/s) of the tracking differentiator that turns the joint potentiometer into q, q', q''.
const JOINT_FILTER_BW: f64 = 60.0;

#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    #[error("controller configuration: {0}")]
    Config(#[from] crate::control::ControlConfigError),
    #[error("controller fault at t = {t_s} s: {fault}")]
    Fault { t_s: f64, fault: ControlFault },
    #[error("identification: {0}")]
    Identify(&'static str),
    #[error("an experiment run panicked")]
    RunPanicked,
    #[error("plot: {0}")]
    Plot(String),
    #[error("telemetry CSV line {line}: {reason}")]
    Csv { line: usize, reason: &'static str },
    #[error("no such experiment")]
    Unknown,
    #[error("io: {0}")]
    Io(#[from] std::io::Error),
}

/// The parameters of the four controllers an experiment compares (defaults: each law's `Default`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tuning {
    pub eeso: EesoParams,
    pub leso: LesoParams,
    pub pid_fc: PidFcParams,
    pub dobc: DobcParams,
}

impl Tuning {
    pub fn gains(&self, kind: ControllerKind) -> Gains {
        match kind {
            ControllerKind::Eeso => Gains::Eeso(self.eeso),
            ControllerKind::Leso => Gains::Leso(self.leso),
            ControllerKind::PidFc => Gains::PidFc(self.pid_fc),
            ControllerKind::Dobc => Gains::Dobc(self.dobc),
        }
    }
}

/// What one run uses besides the controller and the mode.
#[derive(Clone, Copy, Debug)]
pub struct Setup {
    pub plant: SeaParams,
    pub sensors: SensorParams,
    pub human: HumanMotion,
    pub seed: u64,
    pub duration_s: f64,
    /// Control periods between computing a command and the drive applying it (0 ..= `MAX_COMMAND_DELAY`).
    /// 1 is the real loop (computed after SYNC k, applied at SYNC k+1) and what the controllers model; 0 is
    /// the daemon's embedded lockstep simulator, which applies a command over the period before the next
    /// sample; more is delay the controllers do not model.
    pub command_delay: usize,
}

/// Longest command delay a `Setup` may ask for (periods).
pub const MAX_COMMAND_DELAY: usize = 3;

/// The torque limit (Nm) a law's parameters clamp its command to.
pub fn torque_limit_nm(gains: &Gains) -> f64 {
    match gains {
        Gains::Eeso(p) => p.torque_limit_nm,
        Gains::Leso(p) => p.torque_limit_nm,
        Gains::PidFc(p) => p.torque_limit_nm,
        Gains::Dobc(p) => p.torque_limit_nm,
    }
}

impl Setup {
    /// The paper's bench: default plant, joint clamped.
    pub fn bench(seed: u64, duration_s: f64) -> Self {
        Setup {
            plant: SeaParams::default(),
            sensors: SensorParams::default(),
            human: HumanMotion::Fixed,
            seed,
            duration_s,
            command_delay: 1,
        }
    }
}

/// Sampled signals of one run, one entry per control period.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    pub t_s: Vec<f64>,
    pub ref_n: Vec<f64>,
    /// True spring force (N).
    pub force_n: Vec<f64>,
    /// Force from the spring ADC, what the controller saw and what the metrics use (N).
    pub measured_n: Vec<f64>,
    pub cmd_nm: Vec<f64>,
    pub alpha_hat: Vec<f64>,
    /// True joint angle (rad).
    pub joint_rad: Vec<f64>,
    /// The controller's torque limit (Nm), for `at_limit_pct_from`.
    pub torque_limit_nm: f64,
}

impl Trace {
    /// RMS of reference − measured force over samples with t ≥ `from_s`.
    pub fn rmse_from(&self, from_s: f64) -> f64 {
        let mut sum = 0.0;
        let mut n = 0usize;
        for ((t, r), f) in self.t_s.iter().zip(&self.ref_n).zip(&self.measured_n) {
            if *t >= from_s {
                sum += (r - f) * (r - f);
                n += 1;
            }
        }
        if n == 0 {
            f64::NAN
        } else {
            (sum / n as f64).sqrt()
        }
    }

    /// RMS of reference − true spring force over samples with t ≥ `from_s`.
    pub fn rmse_true_from(&self, from_s: f64) -> f64 {
        rms(self
            .samples_from(from_s)
            .map(|k| self.ref_n[k] - self.force_n[k]))
    }

    /// RMS of the true spring force over samples with t ≥ `from_s` (what zero force reflects).
    pub fn rms_true_force_from(&self, from_s: f64) -> f64 {
        rms(self.samples_from(from_s).map(|k| self.force_n[k]))
    }

    /// Total variation of the command per second, Σ|u_k − u_{k−1}| / elapsed time (Nm/s), over t ≥ `from_s`.
    pub fn cmd_tv_nm_per_s_from(&self, from_s: f64) -> f64 {
        let mut ks = self.samples_from(from_s);
        let Some(first) = ks.next() else {
            return f64::NAN;
        };
        let (mut tv, mut last) = (0.0, first);
        for k in ks {
            tv += (self.cmd_nm[k] - self.cmd_nm[last]).abs();
            last = k;
        }
        let span = self.t_s[last] - self.t_s[first];
        if span > 0.0 { tv / span } else { f64::NAN }
    }

    /// Share of cycles (%) with t ≥ `from_s` whose command is at the torque limit.
    pub fn at_limit_pct_from(&self, from_s: f64) -> f64 {
        let lim = self.torque_limit_nm * (1.0 - 1e-9);
        let (mut at, mut n) = (0usize, 0usize);
        for k in self.samples_from(from_s) {
            n += 1;
            if self.cmd_nm[k].abs() >= lim {
                at += 1;
            }
        }
        if n == 0 {
            f64::NAN
        } else {
            100.0 * at as f64 / n as f64
        }
    }

    fn samples_from(&self, from_s: f64) -> impl Iterator<Item = usize> + '_ {
        (0..self.t_s.len()).filter(move |&k| self.t_s[k] >= from_s)
    }
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for x in v {
        sum += x * x;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Run `controller` against the plant for `setup.duration_s` with references from `mode`.
pub fn run(
    controller: &mut Controller,
    mode: &mut Mode,
    setup: &Setup,
) -> Result<Trace, ExperimentError> {
    let mut sea = Sea::try_new(setup.plant, setup.sensors, setup.human, setup.seed)?;
    let k_l = setup.plant.spring_stiffness_n_per_m;
    let sensors = setup.sensors;
    let mut joint = SetpointFilter::new(
        PrefilterParams {
            bw: JOINT_FILTER_BW,
            rate_limit: 1e3,
            accel_limit: 1e6,
        },
        0.0,
    )?;
    let n = (setup.duration_s / DT).round() as usize;
    let mut tr = Trace {
        torque_limit_nm: torque_limit_nm(controller.gains()),
        ..Trace::default()
    };
    for v in [
        &mut tr.t_s,
        &mut tr.ref_n,
        &mut tr.force_n,
        &mut tr.measured_n,
        &mut tr.cmd_nm,
        &mut tr.alpha_hat,
        &mut tr.joint_rad,
    ] {
        v.reserve(n);
    }
    // Commands on their way to the drive: `delay_line[0]` is applied over the next period.
    let delay = setup.command_delay.min(MAX_COMMAND_DELAY);
    let mut delay_line = [0.0; MAX_COMMAND_DELAY + 1];
    for k in 0..n {
        let t = k as f64 * DT;
        let raw = sea.sample();
        let truth = sea.state();
        let force = sensors.force_from_adc(raw.spring_adc, k_l);
        joint.set(sensors.joint_angle_from_adc(raw.joint_adc));
        let j = joint.step(DT);
        let js = JointState {
            q: j.f,
            dq: j.df,
            ddq: j.ddf,
        };
        let r = mode.reference(t, &js, DT);
        let u = controller
            .step(force, &r, DT)
            .map_err(|fault| ExperimentError::Fault { t_s: t, fault })?;
        tr.t_s.push(t);
        tr.ref_n.push(r.f);
        tr.force_n.push(truth.force_n);
        tr.measured_n.push(force);
        tr.cmd_nm.push(u);
        tr.alpha_hat.push(controller.estimates().alpha);
        tr.joint_rad.push(truth.joint_angle_rad);
        delay_line[delay] = u;
        sea.step(delay_line[0] / K_M_NM_PER_A, DT);
        delay_line.copy_within(1..=delay, 0);
    }
    Ok(tr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rmse_is_taken_against_the_measured_force() {
        let tr = Trace {
            t_s: vec![0.0, 1.0, 2.0],
            ref_n: vec![1.0, 1.0, 1.0],
            force_n: vec![1.0, 1.0, 1.0],
            measured_n: vec![1.0, 3.0, -1.0],
            ..Trace::default()
        };
        assert!((tr.rmse_from(0.0) - (8.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((tr.rmse_from(2.0) - 2.0).abs() < 1e-12);
        assert!(tr.rmse_from(5.0).is_nan());
    }

    #[test]
    fn smoothness_is_total_variation_per_second_and_cycles_at_the_limit() {
        let tr = Trace {
            t_s: vec![0.0, 1.0, 2.0, 3.0],
            ref_n: vec![0.0; 4],
            force_n: vec![1.0, -1.0, 1.0, -1.0],
            measured_n: vec![0.0; 4],
            cmd_nm: vec![0.0, 0.1, -0.1, 0.1],
            torque_limit_nm: 0.1,
            ..Trace::default()
        };
        assert!((tr.cmd_tv_nm_per_s_from(0.0) - 0.5 / 3.0).abs() < 1e-12);
        assert!((tr.cmd_tv_nm_per_s_from(1.0) - 0.2).abs() < 1e-12);
        assert!((tr.at_limit_pct_from(0.0) - 75.0).abs() < 1e-12);
        assert!((tr.rmse_true_from(0.0) - 1.0).abs() < 1e-12);
        assert!(tr.cmd_tv_nm_per_s_from(3.0).is_nan());
    }

    #[test]
    fn command_delay_holds_the_command_back_by_whole_periods() {
        // Open loop: a constant command; the drive current (and so the force) starts later with more delay.
        let first_move = |delay| {
            let mut c = Controller::new(Gains::default_for(ControllerKind::Leso)).unwrap();
            let mut mode = Mode::Trajectory(crate::control::Trajectory::Constant { f: 30.0 });
            let setup = Setup {
                command_delay: delay,
                ..Setup::bench(1, 0.02)
            };
            let tr = run(&mut c, &mut mode, &setup).unwrap();
            tr.force_n.iter().position(|f| f.abs() > 1e-6).unwrap()
        };
        assert_eq!(first_move(1), first_move(0) + 1);
        assert_eq!(first_move(3), first_move(0) + 3);
    }

    #[test]
    fn the_loop_reads_the_sensor_and_records_the_truth_beside_it() {
        let mut c = Controller::new(Gains::default_for(ControllerKind::Eeso)).unwrap();
        let mut mode = Mode::Trajectory(crate::control::Trajectory::Sine {
            offset: 0.0,
            amplitude: 20.0,
            hz: 1.0,
        });
        let tr = run(&mut c, &mut mode, &Setup::bench(3, 0.5)).unwrap();
        assert_eq!(tr.measured_n.len(), tr.force_n.len());
        // One spring-ADC step is 0.094 N; the noise is half a step.
        let lsb = 2.4e4 * 0.016 / 4096.0;
        let worst = tr
            .force_n
            .iter()
            .zip(&tr.measured_n)
            .fold(0.0f64, |m, (f, y)| m.max((f - y).abs()));
        assert!(worst > 0.0 && worst < 4.0 * lsb, "sensor error {worst}");
    }
}
