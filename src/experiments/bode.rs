//! Closed-loop frequency response F/F_d of LESO-MFFC against EESO-MFFC for several α / α0 (figs 3 and 5):
//! analytic for the LESO from (23) (with the denominator's observer factor s³ + l1 s² + l2 s, the order
//! (22) gives; the printed (23) swaps l1 and l2), and measured on the simulated plant for both by
//! single-frequency correlation over whole periods after the loop settled.

use core::f64::consts::TAU;

use nalgebra::Complex;

use super::harness::{ExperimentError, Setup, Tuning, run};
use super::report::{Figure, Panel, Report, Row, Series};
use super::tracking::{ALPHAS, Length};
use crate::control::{Controller, ControllerKind, EesoParams, Gains, LesoParams, Mode, Trajectory};
use crate::plant::SeaParams;

/// Test frequencies (Hz).
pub const FREQS_HZ: [f64; 9] = [0.2, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0];
const QUICK_FREQS_HZ: [f64; 3] = [0.5, 3.0, 12.0];
/// Sine amplitude of the measurement (N): as the tracking task, so friction weighs the same.
const AMPLITUDE_N: f64 = super::tracking::AMPLITUDE_N;
const SETTLE_S: f64 = 1.5;

/// (23): F/F_d of LESO-MFFC on b/(s² + a1 s + a2) at s = jω.
pub fn leso_analytic(p: &LesoParams, b: f64, a1: f64, a2: f64, w: f64) -> Complex<f64> {
    let s = Complex::new(0.0, w);
    let (kp, kd) = (p.wc * p.wc, 2.0 * p.wc);
    let (l1, l2, l3) = (3.0 * p.wo, 3.0 * p.wo * p.wo, p.wo.powi(3));
    let pc = s * s + kd * s + kp;
    let obs = s * s * s + l1 * s * s + l2 * s;
    let c = (kd * s + kp) * obs + l3 * pc;
    pc * (obs + l3) / ((p.alpha / b) * (s * s + a1 * s + a2) * obs + c)
}

/// Gain and phase of F/F_d measured at `hz`.
fn measure(gains: Gains, hz: f64, seed: u64) -> Result<Complex<f64>, ExperimentError> {
    let periods = (hz * 1.0).ceil().max(2.0);
    let duration = SETTLE_S + periods / hz;
    let mut c = Controller::new(gains)?;
    let mut mode = Mode::Trajectory(Trajectory::Sine {
        offset: 0.0,
        amplitude: AMPLITUDE_N,
        hz,
    });
    let tr = run(&mut c, &mut mode, &Setup::bench(seed, duration))?;
    let (mut xr, mut xf) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
    for ((t, r), f) in tr.t_s.iter().zip(&tr.ref_n).zip(&tr.measured_n) {
        if *t >= SETTLE_S {
            let e = Complex::new(0.0, -TAU * hz * t).exp();
            xr += e * *r;
            xf += e * *f;
        }
    }
    Ok(xf / xr)
}

fn db(g: Complex<f64>) -> f64 {
    20.0 * g.norm().log10()
}

pub fn bode(tuning: &Tuning, seed: u64, len: Length) -> Result<Report, ExperimentError> {
    let freqs: &[f64] = if len == Length::Full {
        &FREQS_HZ
    } else {
        &QUICK_FREQS_HZ
    };
    let plant = SeaParams::default();
    let (b, a1, a2) = (
        plant.force_model_b(),
        plant.force_model_a1(),
        plant.force_model_a2(),
    );
    let mut rep = Report::default();
    let mut gain = Panel::empty("|F/F_d| (dB)");
    let mut phase = Panel::empty("phase (deg)");
    for alpha in ALPHAS {
        let p = LesoParams {
            alpha,
            ..tuning.leso
        };
        let label = format!("leso {alpha:.0e} (23)");
        let pts: Vec<(f64, Complex<f64>)> = (0..=60)
            .map(|i| {
                let hz = 0.1 * 10f64.powf(f64::from(i) / 30.0);
                (hz, leso_analytic(&p, b, a1, a2, TAU * hz))
            })
            .collect();
        gain.series.push(Series {
            label: label.clone(),
            points: pts.iter().map(|(f, g)| (*f, db(*g))).collect(),
        });
        phase.series.push(Series {
            label,
            points: pts
                .iter()
                .map(|(f, g)| (*f, g.arg().to_degrees()))
                .collect(),
        });
        for &hz in freqs {
            let g = leso_analytic(&p, b, a1, a2, TAU * hz);
            rep.rows.push(Row::Bode {
                controller: ControllerKind::Leso.name(),
                alpha,
                source: "analytic",
                freq_hz: hz,
                gain_db: db(g),
                phase_deg: g.arg().to_degrees(),
            });
        }
    }
    for kind in [ControllerKind::Leso, ControllerKind::Eeso] {
        for alpha in ALPHAS {
            let gains = match kind {
                ControllerKind::Eeso => Gains::Eeso(EesoParams {
                    alpha0: alpha,
                    ..tuning.eeso
                }),
                _ => Gains::Leso(LesoParams {
                    alpha,
                    ..tuning.leso
                }),
            };
            let mut g_pts = Vec::new();
            let mut p_pts = Vec::new();
            for &hz in freqs {
                let g = measure(gains, hz, seed)?;
                rep.rows.push(Row::Bode {
                    controller: kind.name(),
                    alpha,
                    source: "measured",
                    freq_hz: hz,
                    gain_db: db(g),
                    phase_deg: g.arg().to_degrees(),
                });
                g_pts.push((hz, db(g)));
                p_pts.push((hz, g.arg().to_degrees()));
            }
            let label = format!("{} {alpha:.0e} measured", kind.name());
            gain.series.push(Series {
                label: label.clone(),
                points: g_pts,
            });
            phase.series.push(Series {
                label,
                points: p_pts,
            });
        }
    }
    rep.figures.push(Figure {
        name: "bode".into(),
        title: "Closed-loop F/F_d: LESO (23) and measured LESO / EESO".into(),
        x_label: "f (Hz)".into(),
        log_x: true,
        panels: vec![gain, phase],
    });
    Ok(rep)
}
