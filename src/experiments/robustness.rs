//! Robustness (issue 10): a seeded Monte Carlo over plants that are not the nominal one. Every law keeps its
//! default tuning (DOBC its nominal model (61)), and each runs the four tasks on every plant: tracking the
//! 40 N sine at 0.3 and 3 Hz on the clamped joint, zero force while the operator moves the joint (fig 12),
//! impedance with push and release (fig 13). RMSE is taken on the plant's true spring force (zero force: the
//! RMS of the true force).
//!
//! The plant of seed s multiplies the default `SeaParams` by factors drawn log-uniformly from `RANGES`
//! (an integer extra delay uniformly from 0 ..= 2 periods). These ranges, the seeds (s = seed … seed + N − 1)
//! and the baselines' tunings were fixed before the EESO's α̂ update was tuned, and are not retuned after:
//! - spring stiffness ×0.6 … 1.5 with the force sensing calibrated to each plant (the spring pot still reads
//!   deflection; the force is computed with the plant's own stiffness), so it changes b and a2, not the
//!   measurement's scale error;
//! - screw friction ×0.5 … 2 (all of (62) scaled);
//! - motor and screw inertia ×0.7 … 1.5 (one factor for both);
//! - link inertia ×0.5 … 3;
//! - drive current-loop time constant ×0.5 … 3;
//! - 0 … 2 extra periods of command delay (unmodelled by every law);
//! - sensor noise ×0.5 … 3 (spring and joint pots).
//!
//! Cost: 16 runs (106 s simulated) per plant; 50 plants take 1.9-5.3 s wall (3.6-5.0 s CPU) in a release
//! build on this 2-vCPU machine, 200 plants 19 s with one core free.
//!
//! A run is unstable if the controller faulted, a state became non-finite, or the true force left
//! ±`FORCE_LIMIT_N` (where the daemon's supervisor stops the actuator). Unstable runs are counted and left
//! out of the RMSE statistics (an RMSE of a diverging run says nothing but that it diverged).

use super::harness::{ExperimentError, Setup, Trace, Tuning, run};
use super::interaction::{self, MOVE, PUSH};
use super::report::{Figure, Hue, Panel, Report, Row, Series, Stroke};
use super::tracking::{self, AMPLITUDE_N, Length};
use crate::control::{Controller, ControllerKind, ImpedanceParams, Mode, Trajectory};
use crate::plant::{HumanMotion, SeaParams, SensorParams};

/// Plants the CLI runs unless told otherwise.
pub const DEFAULT_PLANTS: usize = 50;

/// |true force| beyond this (N) counts as unstable: the daemon's `limits.force_n` in config/sim.toml.
pub const FORCE_LIMIT_N: f64 = 150.0;

/// (low, high) multiplier of each perturbed quantity of the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ranges {
    pub spring_stiffness: (f64, f64),
    pub friction: (f64, f64),
    pub rotor_inertia: (f64, f64),
    pub link_inertia: (f64, f64),
    pub current_lag: (f64, f64),
    pub sensor_noise: (f64, f64),
    /// Extra command delay is drawn from 0 ..= this (periods).
    pub max_extra_delay: usize,
}

/// The ranges (fixed before the α̂ update was tuned).
pub const RANGES: Ranges = Ranges {
    spring_stiffness: (0.6, 1.5),
    friction: (0.5, 2.0),
    rotor_inertia: (0.7, 1.5),
    link_inertia: (0.5, 3.0),
    current_lag: (0.5, 3.0),
    sensor_noise: (0.5, 3.0),
    max_extra_delay: 2,
};

/// One drawn plant: its multipliers and extra delay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Perturbation {
    pub seed: u64,
    pub spring_stiffness: f64,
    pub friction: f64,
    pub rotor_inertia: f64,
    pub link_inertia: f64,
    pub current_lag: f64,
    pub sensor_noise: f64,
    pub extra_delay: usize,
}

/// Keeps the draw's random stream apart from the sensor noise, which is seeded with the same number.
const DRAW_STREAM: u64 = 0x0B05_7A11_5EA0_0010;

/// SplitMix64 (the plant's noise generator keeps its own private): the same seed, the same plants everywhere.
struct SplitMix64(u64);

impl SplitMix64 {
    fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

impl Perturbation {
    /// The plant of `seed`: each multiplier log-uniform in its range, the delay uniform.
    pub fn draw(seed: u64, ranges: &Ranges) -> Self {
        let mut bits = SplitMix64::new(seed ^ DRAW_STREAM);
        let mut unit = move || (bits.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        let mut factor = |(lo, hi): (f64, f64)| (lo.ln() + unit() * (hi / lo).ln()).exp();
        let spring_stiffness = factor(ranges.spring_stiffness);
        let friction = factor(ranges.friction);
        let rotor_inertia = factor(ranges.rotor_inertia);
        let link_inertia = factor(ranges.link_inertia);
        let current_lag = factor(ranges.current_lag);
        let sensor_noise = factor(ranges.sensor_noise);
        let extra = (unit() * (ranges.max_extra_delay + 1) as f64) as usize;
        Perturbation {
            seed,
            spring_stiffness,
            friction,
            rotor_inertia,
            link_inertia,
            current_lag,
            sensor_noise,
            extra_delay: extra.min(ranges.max_extra_delay),
        }
    }

    /// The nominal plant (every factor 1, no extra delay).
    pub fn nominal(seed: u64) -> Self {
        Perturbation {
            seed,
            spring_stiffness: 1.0,
            friction: 1.0,
            rotor_inertia: 1.0,
            link_inertia: 1.0,
            current_lag: 1.0,
            sensor_noise: 1.0,
            extra_delay: 0,
        }
    }

    /// The default plant and sensors with these multipliers applied.
    pub fn apply(&self, plant: SeaParams, sensors: SensorParams) -> (SeaParams, SensorParams) {
        let mut p = plant;
        p.spring_stiffness_n_per_m *= self.spring_stiffness;
        p.friction.scale *= self.friction;
        p.motor_inertia_kg_m2 *= self.rotor_inertia;
        p.screw_inertia_kg_m2 *= self.rotor_inertia;
        p.link.inertia_kg_m2 *= self.link_inertia;
        p.drive.current_time_constant_s *= self.current_lag;
        let mut s = sensors;
        s.adc_noise_lsb *= self.sensor_noise;
        s.joint_pot_noise_lsb *= self.sensor_noise;
        (p, s)
    }

    /// A bench on this plant for `human` and `duration_s`.
    pub fn setup(&self, human: HumanMotion, duration_s: f64) -> Setup {
        let (plant, sensors) = self.apply(SeaParams::default(), SensorParams::default());
        Setup {
            plant,
            sensors,
            human,
            seed: self.seed,
            duration_s,
            command_delay: 1 + self.extra_delay,
        }
    }
}

/// The four tasks, in report order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    Tracking03,
    Tracking3,
    ZeroForce,
    Impedance,
}

impl Task {
    pub const ALL: [Task; 4] = [
        Task::Tracking03,
        Task::Tracking3,
        Task::ZeroForce,
        Task::Impedance,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Task::Tracking03 => "tracking-0.3hz",
            Task::Tracking3 => "tracking-3hz",
            Task::ZeroForce => "zero-force",
            Task::Impedance => "impedance",
        }
    }
}

/// What one run of one law on one task and plant gave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// RMSE on the true force (N); NaN if unstable.
    pub rmse_n: f64,
    pub cmd_tv_nm_per_s: f64,
    pub unstable: bool,
}

fn mode_and_setup(
    task: Task,
    p: &Perturbation,
    len: Length,
) -> Result<(Mode, Setup), ExperimentError> {
    let sine = |hz: f64| {
        Mode::Trajectory(Trajectory::Sine {
            offset: 0.0,
            amplitude: AMPLITUDE_N,
            hz,
        })
    };
    Ok(match task {
        Task::Tracking03 => (
            sine(0.3),
            p.setup(HumanMotion::Fixed, tracking::duration_s(0.3, len)),
        ),
        Task::Tracking3 => (
            sine(3.0),
            p.setup(HumanMotion::Fixed, tracking::duration_s(3.0, len)),
        ),
        Task::ZeroForce => (
            Mode::ZeroForce,
            p.setup(MOVE, interaction::zero_force_duration_s(len)),
        ),
        Task::Impedance => (
            Mode::Impedance(ImpedanceParams::default().validate()?),
            p.setup(PUSH, interaction::impedance_duration_s(len)),
        ),
    })
}

fn score(task: Task, tr: &Trace) -> Outcome {
    let diverged = tr.force_n.iter().chain(&tr.cmd_nm).any(|v| !v.is_finite())
        || tr.force_n.iter().any(|f| f.abs() > FORCE_LIMIT_N);
    let rmse = match task {
        Task::ZeroForce => tr.rms_true_force_from(0.0),
        _ => tr.rmse_true_from(0.0),
    };
    Outcome {
        rmse_n: if diverged { f64::NAN } else { rmse },
        cmd_tv_nm_per_s: tr.cmd_tv_nm_per_s_from(0.0),
        unstable: diverged,
    }
}

/// One law, one task, one plant.
pub fn run_one(
    tuning: &Tuning,
    kind: ControllerKind,
    task: Task,
    p: &Perturbation,
    len: Length,
) -> Result<Outcome, ExperimentError> {
    let mut c = Controller::new(tuning.gains(kind))?;
    let (mut mode, setup) = mode_and_setup(task, p, len)?;
    match run(&mut c, &mut mode, &setup) {
        Ok(tr) => Ok(score(task, &tr)),
        Err(ExperimentError::Fault { .. }) => Ok(Outcome {
            rmse_n: f64::NAN,
            cmd_tv_nm_per_s: f64::NAN,
            unstable: true,
        }),
        Err(e) => Err(e),
    }
}

/// Every law on every task of one plant: `[law][task]` in `ControllerKind::ALL` × `Task::ALL` order.
pub type PlantOutcomes = [[Outcome; 4]; 4];

fn run_plant(
    tuning: &Tuning,
    p: &Perturbation,
    len: Length,
) -> Result<PlantOutcomes, ExperimentError> {
    let mut out = [[Outcome {
        rmse_n: f64::NAN,
        cmd_tv_nm_per_s: f64::NAN,
        unstable: true,
    }; 4]; 4];
    for (i, kind) in ControllerKind::ALL.into_iter().enumerate() {
        for (j, task) in Task::ALL.into_iter().enumerate() {
            out[i][j] = run_one(tuning, kind, task, p, len)?;
        }
    }
    Ok(out)
}

/// Every plant of seeds `seed .. seed + plants`, spread over the machine's cores with scoped threads.
pub fn run_plants(
    tuning: &Tuning,
    seed: u64,
    plants: usize,
    len: Length,
) -> Result<Vec<(Perturbation, PlantOutcomes)>, ExperimentError> {
    let draws: Vec<Perturbation> = (0..plants as u64)
        .map(|k| Perturbation::draw(seed + k, &RANGES))
        .collect();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, plants.max(1));
    let chunk = plants.div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = draws
            .chunks(chunk)
            .map(|part| {
                scope.spawn(move || {
                    part.iter()
                        .map(|p| run_plant(tuning, p, len).map(|o| (*p, o)))
                        .collect::<Result<Vec<_>, _>>()
                })
            })
            .collect();
        let mut all = Vec::with_capacity(plants);
        for h in handles {
            all.extend(h.join().unwrap_or(Err(ExperimentError::RunPanicked))?);
        }
        Ok(all)
    })
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The per-law, per-task summary rows of a set of outcomes.
pub fn summarize(results: &[(Perturbation, PlantOutcomes)]) -> Vec<Row> {
    let mut rows = Vec::new();
    for (j, task) in Task::ALL.into_iter().enumerate() {
        for (i, kind) in ControllerKind::ALL.into_iter().enumerate() {
            let outs = results.iter().map(|(_, o)| o[i][j]);
            let unstable = outs.clone().filter(|o| o.unstable).count();
            let mut rmse: Vec<f64> = outs
                .clone()
                .filter(|o| !o.unstable)
                .map(|o| o.rmse_n)
                .collect();
            let mut tv: Vec<f64> = outs
                .filter(|o| o.cmd_tv_nm_per_s.is_finite())
                .map(|o| o.cmd_tv_nm_per_s)
                .collect();
            let worst = rmse.iter().copied().fold(f64::NAN, f64::max);
            rows.push(Row::Robustness {
                controller: kind.name(),
                task: task.name(),
                median_rmse_n: median(&mut rmse),
                worst_rmse_n: worst,
                median_cmd_tv_nm_per_s: median(&mut tv),
                unstable,
            });
        }
    }
    rows
}

/// The experiment: `plants` plants from `seed` on; rows per law and task, one figure of RMSE per plant.
pub fn robustness(
    tuning: &Tuning,
    seed: u64,
    plants: usize,
    len: Length,
) -> Result<Report, ExperimentError> {
    let results = run_plants(tuning, seed, plants, len)?;
    let rows = summarize(&results);
    let mut panels = Vec::new();
    for (j, task) in Task::ALL.into_iter().enumerate() {
        let mut panel = Panel::empty("RMSE on the true force (N)");
        panel.title = task.name().to_string();
        for (i, kind) in ControllerKind::ALL.into_iter().enumerate() {
            let points = results
                .iter()
                .filter(|(_, o)| !o[i][j].unstable)
                .map(|(p, o)| (p.seed as f64, o[i][j].rmse_n))
                .collect();
            panel.series.push(
                Series::line(kind.name().to_uppercase(), Hue::Controller(kind), points)
                    .with_stroke(Stroke::Markers),
            );
        }
        panels.push(panel);
    }
    Ok(Report {
        rows,
        figures: vec![Figure {
            name: "robustness".into(),
            title: format!(
                "Default tunings on {plants} perturbed plants (seeds {seed} … {})",
                seed + plants as u64 - 1
            ),
            x_label: "plant seed".into(),
            log_x: false,
            columns: 2,
            panels,
        }],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_seeded_inside_their_ranges_and_cover_them() {
        let draws: Vec<_> = (1..=200).map(|s| Perturbation::draw(s, &RANGES)).collect();
        assert_eq!(draws[0], Perturbation::draw(1, &RANGES));
        assert_ne!(draws[0], draws[1]);
        let r = RANGES;
        let within = |v: f64, (lo, hi): (f64, f64)| v >= lo && v <= hi;
        for d in &draws {
            assert!(within(d.spring_stiffness, r.spring_stiffness));
            assert!(within(d.friction, r.friction));
            assert!(within(d.rotor_inertia, r.rotor_inertia));
            assert!(within(d.link_inertia, r.link_inertia));
            assert!(within(d.current_lag, r.current_lag));
            assert!(within(d.sensor_noise, r.sensor_noise));
            assert!(d.extra_delay <= r.max_extra_delay);
        }
        // Both ends of a range and every delay occur in 200 draws.
        let lo = draws
            .iter()
            .map(|d| d.link_inertia)
            .fold(f64::MAX, f64::min);
        let hi = draws.iter().map(|d| d.link_inertia).fold(0.0, f64::max);
        assert!(lo < 0.6 && hi > 2.5, "link inertia {lo} … {hi}");
        for delay in 0..=2 {
            assert!(draws.iter().any(|d| d.extra_delay == delay));
        }
    }

    #[test]
    fn the_perturbation_scales_the_plant_it_names() {
        let d = Perturbation {
            seed: 1,
            spring_stiffness: 1.5,
            friction: 2.0,
            rotor_inertia: 0.7,
            link_inertia: 3.0,
            current_lag: 0.5,
            sensor_noise: 3.0,
            extra_delay: 2,
        };
        let (p0, s0) = (SeaParams::default(), SensorParams::default());
        let (p, s) = d.apply(p0, s0);
        assert_eq!(
            p.spring_stiffness_n_per_m,
            1.5 * p0.spring_stiffness_n_per_m
        );
        assert_eq!(p.friction.scale, 2.0 * p0.friction.scale);
        assert!((p.rotor_inertia_kg_m2() / p0.rotor_inertia_kg_m2() - 0.7).abs() < 1e-12);
        assert_eq!(p.link.inertia_kg_m2, 3.0 * p0.link.inertia_kg_m2);
        assert_eq!(
            p.drive.current_time_constant_s,
            0.5 * p0.drive.current_time_constant_s
        );
        assert_eq!(s.adc_noise_lsb, 3.0 * s0.adc_noise_lsb);
        // b = G k_l / J scales with stiffness over inertia.
        assert!((p.force_model_b() / p0.force_model_b() - 1.5 / 0.7).abs() < 1e-12);
        assert_eq!(d.setup(HumanMotion::Fixed, 1.0).command_delay, 3);
        assert_eq!(Perturbation::nominal(1).apply(p0, s0), (p0, s0));
    }

    #[test]
    fn a_run_leaving_the_force_range_or_non_finite_is_unstable_and_has_no_rmse() {
        let tr = |f: f64| Trace {
            t_s: vec![0.0, 0.001, 0.002],
            ref_n: vec![0.0; 3],
            force_n: vec![0.0, f, 0.0],
            measured_n: vec![0.0; 3],
            cmd_nm: vec![0.0, 0.01, 0.0],
            torque_limit_nm: 0.1,
            ..Trace::default()
        };
        let fine = score(Task::Tracking3, &tr(100.0));
        assert!(!fine.unstable && (fine.rmse_n - (1e4f64 / 3.0).sqrt()).abs() < 1e-9);
        assert!((fine.cmd_tv_nm_per_s - 10.0).abs() < 1e-9);
        for f in [FORCE_LIMIT_N + 1.0, -FORCE_LIMIT_N - 1.0, f64::NAN] {
            let o = score(Task::ZeroForce, &tr(f));
            assert!(o.unstable && o.rmse_n.is_nan(), "{f}: {o:?}");
        }
        let rows = summarize(&[(Perturbation::nominal(1), [[fine; 4]; 4])]);
        assert_eq!(rows.len(), 16);
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&mut []).is_nan());
    }
}
