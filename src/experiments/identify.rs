//! Identify P_n(s) = b / (s² + a1 s + a2) from a current chirp on the clamped plant, as the paper did for
//! (61). The force (from the spring ADC) and the torque command go through the same state-variable filter
//! Λ(s) = λ²/(s+λ)², which gives F_f, F_f', F_f'' without differentiating noise; then least squares on
//! F_f'' = −a1 F_f' − a2 F_f + b·Λ[u − k_m i_f(v)]. As in the paper, the friction model (62) is identified
//! separately and taken as known, evaluated at the force velocity from the encoder (central difference,
//! zero phase: a lagging velocity biases the fit by 20 %); its viscous part is collinear with the motor damping (both ∝ the force
//! velocity v with the joint clamped), so without it a1 would come out as a1 + b k_m·(viscous slope).

use nalgebra::{Matrix3, Vector3};

use super::harness::{DT, ExperimentError, Setup};
use super::report::{Figure, Hue, Panel, Report, Row, Series, Stroke};
use super::tracking::Length;
use crate::control::filters::Biquad;
use crate::control::{FrictionModel, K_M_NM_PER_A, Trajectory};
use crate::plant::{Sea, SeaParams};

/// Chirp of drive current: 1.5 A from 0.5 Hz to 10 Hz (about ±90 N, inside the spring ADC range).
const CHIRP_A: f64 = 1.5;
const F0_HZ: f64 = 0.5;
const F1_HZ: f64 = 10.0;
/// State-variable filter bandwidth (rad/s).
const LAMBDA: f64 = 60.0;

/// One recorded period: (t s, measured force N, torque command Nm).
pub type Sample = (f64, f64, f64);

/// The fitted model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fit {
    pub b: f64,
    pub a1: f64,
    pub a2: f64,
}

fn svf() -> [Biquad; 3] {
    let l2 = LAMBDA * LAMBDA;
    let den = [2.0 * LAMBDA, l2];
    [
        Biquad::new([0.0, 0.0, l2], den),
        Biquad::new([0.0, l2, 0.0], den),
        Biquad::new([l2, 0.0, 0.0], den),
    ]
}

/// Run the chirp and fit; also returns (t, measured force, torque) for the figure.
pub fn fit(
    plant: SeaParams,
    seed: u64,
    duration_s: f64,
) -> Result<(Fit, Vec<Sample>), ExperimentError> {
    let setup = Setup {
        plant,
        ..Setup::bench(seed, duration_s)
    };
    let mut sea = Sea::try_new(setup.plant, setup.sensors, setup.human, setup.seed)?;
    let k_l = setup.plant.spring_stiffness_n_per_m;
    let g = setup.plant.screw_gain_m_per_rad();
    let chirp = Trajectory::Chirp {
        offset: 0.0,
        amplitude: CHIRP_A,
        f0_hz: F0_HZ,
        f1_hz: F1_HZ,
        duration: duration_s,
    }
    .validate()?;
    let n = (duration_s / DT).round() as usize;
    // Offline: record first, then fit with a zero-phase (central difference) encoder velocity.
    let mut samples = Vec::with_capacity(n);
    let mut angle = Vec::with_capacity(n);
    for k in 0..n {
        let t = k as f64 * DT;
        let current = chirp.eval(t).f;
        let raw = sea.sample();
        let force = setup.sensors.force_from_adc(raw.spring_adc, k_l);
        samples.push((t, force, current * K_M_NM_PER_A));
        angle.push(setup.sensors.motor_angle_from_counts(raw.encoder_counts));
        sea.step(current, DT);
    }
    let [mut f0, mut f1, mut f2] = svf();
    let [mut u0, _, _] = svf();
    let friction = FrictionModel::default();
    let mut ata = Matrix3::<f64>::zeros();
    let mut aty = Vector3::<f64>::zeros();
    let settle = (1.0 / DT) as usize;
    for k in 1..n.saturating_sub(1) {
        let force = samples[k].1;
        // Force velocity k_l·G·θ' from the encoder, centred on this sample.
        let v = k_l * g * (angle[k + 1] - angle[k - 1]) / (2.0 * DT);
        // The torque that acted up to this sample is the one held over the last period.
        let u = samples[k - 1].2 - K_M_NM_PER_A * friction.current_a(v);
        let (ff, ffd, ffdd) = (f0.step(force, DT), f1.step(force, DT), f2.step(force, DT));
        let uf = u0.step(u, DT);
        if k >= settle {
            let row = Vector3::new(-ffd, -ff, uf);
            ata += row * row.transpose();
            aty += row * ffdd;
        }
    }
    let theta = ata
        .try_inverse()
        .map(|inv| inv * aty)
        .ok_or(ExperimentError::Identify("regression matrix is singular"))?;
    if !theta.iter().all(|v| v.is_finite()) {
        return Err(ExperimentError::Identify("non-finite fit"));
    }
    Ok((
        Fit {
            a1: theta[0],
            a2: theta[1],
            b: theta[2],
        },
        samples,
    ))
}

/// `identify`: one row with the fit and the plant's true (61)-style parameters.
pub fn identify(seed: u64, len: Length) -> Result<Report, ExperimentError> {
    let duration = if len == Length::Full { 30.0 } else { 15.0 };
    let p = SeaParams::default();
    let (fit, samples) = fit(p, seed, duration)?;
    let mut rep = Report::default();
    rep.rows.push(Row::Identify {
        b: fit.b,
        a1: fit.a1,
        a2: fit.a2,
        b_true: p.force_model_b(),
        a1_true: p.force_model_a1(),
        a2_true: p.force_model_a2(),
    });
    let step = 5;
    rep.figures.push(Figure {
        name: "identify".into(),
        title: "Identification chirp: measured force and torque command".into(),
        x_label: "t (s)".into(),
        log_x: false,
        columns: 1,
        panels: vec![
            Panel {
                series: vec![
                    Series::line(
                        "measured force",
                        Hue::Plain(0),
                        samples.iter().step_by(step).map(|s| (s.0, s.1)).collect(),
                    )
                    .with_stroke(Stroke::Thin),
                ],
                ..Panel::empty("force (N)")
            },
            Panel {
                series: vec![
                    Series::line(
                        "torque command u",
                        Hue::Plain(1),
                        samples.iter().step_by(step).map(|s| (s.0, s.2)).collect(),
                    )
                    .with_stroke(Stroke::Thin),
                ],
                ..Panel::empty("motor torque u (Nm)")
            },
        ],
    });
    Ok(rep)
}
