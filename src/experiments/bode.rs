//! Closed-loop frequency response F/F_d of LESO-MFFC against EESO-MFFC for several α / α0 (figs 3 and 5):
//! analytic for the LESO from (23) (with the denominator's observer factor s³ + l1 s² + l2 s, the order
//! (22) gives; the printed (23) swaps l1 and l2), and measured on the simulated plant for both by
//! single-frequency correlation over whole periods after the loop settled.

use core::f64::consts::TAU;

use nalgebra::Complex;

use super::harness::{ExperimentError, Setup, Tuning, run};
use super::report::{Figure, Hue, Panel, Report, Row, Series, Stroke};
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

/// The phase of `g` (deg) moved by whole turns to within 180° of `near`.
fn phase_near(g: Complex<f64>, near: f64) -> f64 {
    let p = g.arg().to_degrees();
    p - 360.0 * ((p - near) / 360.0).round()
}

/// Phases (deg) in order of rising frequency, each within 180° of the one before, starting from the principal
/// value (a closed loop with unit DC gain starts near 0°).
fn unwrap_deg(gains: &[Complex<f64>]) -> Vec<f64> {
    let mut prev = gains.first().map_or(0.0, |g| g.arg().to_degrees());
    gains
        .iter()
        .map(|g| {
            prev = phase_near(*g, prev);
            prev
        })
        .collect()
}

/// (23) on `n` log-spaced frequencies from `lo_hz` to `hi_hz`: (Hz, dB, unwrapped phase in deg).
fn analytic_curve(p: &LesoParams, lo_hz: f64, hi_hz: f64, n: usize) -> Vec<(f64, f64, f64)> {
    let plant = SeaParams::default();
    let (b, a1, a2) = (
        plant.force_model_b(),
        plant.force_model_a1(),
        plant.force_model_a2(),
    );
    let hz: Vec<f64> = (0..n)
        .map(|i| lo_hz * (hi_hz / lo_hz).powf(i as f64 / (n - 1).max(1) as f64))
        .collect();
    let g: Vec<Complex<f64>> = hz
        .iter()
        .map(|f| leso_analytic(p, b, a1, a2, TAU * f))
        .collect();
    let phase = unwrap_deg(&g);
    hz.iter()
        .zip(&g)
        .zip(phase)
        .map(|((f, g), ph)| (*f, db(*g), ph))
        .collect()
}

/// Frequency from which the analytic phase is unwrapped for the table rows (Hz), well below any test
/// frequency so the rows carry the same branch as the figure.
const UNWRAP_FROM_HZ: f64 = 0.01;

pub fn bode(tuning: &Tuning, seed: u64, len: Length) -> Result<Report, ExperimentError> {
    let freqs: &[f64] = if len == Length::Full {
        &FREQS_HZ
    } else {
        &QUICK_FREQS_HZ
    };
    let (f_lo, f_hi) = (freqs[0] / 2.0, freqs[freqs.len() - 1] * 1.5);
    let mut rep = Report::default();
    let gain_label = "|F/F_d| (dB)";
    let phase_label = "phase of F/F_d (deg, unwrapped)";
    let mut leso_gain = Panel {
        title: "LESO-MFFC, α swept: lines (23), markers measured".into(),
        ..Panel::empty(gain_label)
    };
    let mut eeso_gain = Panel {
        title: "EESO-MFFC, α0 swept: measured".into(),
        ..Panel::empty(gain_label)
    };
    let mut leso_phase = Panel::empty(phase_label);
    let mut eeso_phase = Panel::empty(phase_label);
    for alpha in ALPHAS {
        let p = LesoParams {
            alpha,
            ..tuning.leso
        };
        let label = format!("α = {alpha:.0e}, (23)");
        let curve = analytic_curve(&p, f_lo, f_hi, 100);
        leso_gain.series.push(Series::line(
            label.clone(),
            Hue::Alpha(alpha),
            curve.iter().map(|c| (c.0, c.1)).collect(),
        ));
        leso_phase.series.push(Series::line(
            label,
            Hue::Alpha(alpha),
            curve.iter().map(|c| (c.0, c.2)).collect(),
        ));
        for &hz in freqs {
            let (_, gain_db, phase_deg) = analytic_curve(&p, UNWRAP_FROM_HZ, hz, 200)
                .last()
                .copied()
                .unwrap_or((hz, f64::NAN, f64::NAN));
            rep.rows.push(Row::Bode {
                controller: ControllerKind::Leso.name(),
                alpha,
                source: "analytic",
                freq_hz: hz,
                gain_db,
                phase_deg,
            });
        }
    }
    for kind in [ControllerKind::Leso, ControllerKind::Eeso] {
        for alpha in ALPHAS {
            let (gains, symbol) = match kind {
                ControllerKind::Eeso => (
                    Gains::Eeso(EesoParams {
                        alpha0: alpha,
                        ..tuning.eeso
                    }),
                    "α0",
                ),
                _ => (
                    Gains::Leso(LesoParams {
                        alpha,
                        ..tuning.leso
                    }),
                    "α",
                ),
            };
            let g = freqs
                .iter()
                .map(|&hz| measure(gains, hz, seed))
                .collect::<Result<Vec<_>, _>>()?;
            // The LESO's measured phase on the branch of (23) at the same frequency (the measurement is too
            // sparse, and at α = 1e8 too weak, to unwrap on its own); the EESO's unwrapped along frequency.
            let phase = match gains {
                Gains::Leso(p) => freqs
                    .iter()
                    .zip(&g)
                    .map(|(&hz, g)| {
                        let near = analytic_curve(&p, UNWRAP_FROM_HZ, hz, 200)
                            .last()
                            .map_or(0.0, |c| c.2);
                        phase_near(*g, near)
                    })
                    .collect(),
                _ => unwrap_deg(&g),
            };
            for ((&hz, g), &phase_deg) in freqs.iter().zip(&g).zip(&phase) {
                rep.rows.push(Row::Bode {
                    controller: kind.name(),
                    alpha,
                    source: "measured",
                    freq_hz: hz,
                    gain_db: db(*g),
                    phase_deg,
                });
            }
            let label = format!("{symbol} = {alpha:.0e}, measured");
            let measured = |pts: Vec<(f64, f64)>| {
                Series::line(label.clone(), Hue::Alpha(alpha), pts).with_stroke(Stroke::Markers)
            };
            let g_pts = freqs.iter().zip(&g).map(|(f, g)| (*f, db(*g))).collect();
            let p_pts = freqs.iter().copied().zip(phase.iter().copied()).collect();
            let (gain, phase) = match kind {
                ControllerKind::Eeso => (&mut eeso_gain, &mut eeso_phase),
                _ => (&mut leso_gain, &mut leso_phase),
            };
            gain.series.push(measured(g_pts));
            phase.series.push(measured(p_pts));
        }
    }
    rep.figures.push(Figure {
        name: "bode".into(),
        title: "Closed-loop response F/F_d on the clamped bench (figs 3 and 5)".into(),
        x_label: "frequency (Hz)".into(),
        log_x: true,
        columns: 2,
        panels: vec![leso_gain, eeso_gain, leso_phase, eeso_phase],
    });
    Ok(rep)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_unwraps_through_minus_180_degrees() {
        let deg: Vec<f64> = (0..12).map(|i| -30.0 * f64::from(i)).collect();
        let g: Vec<Complex<f64>> = deg
            .iter()
            .map(|d| Complex::from_polar(2.0, d.to_radians()))
            .collect();
        for (u, d) in unwrap_deg(&g).iter().zip(&deg) {
            assert!((u - d).abs() < 1e-9, "{u} vs {d}");
        }
        assert!(
            (phase_near(Complex::from_polar(1.0, 170f64.to_radians()), -200.0) + 190.0).abs()
                < 1e-9
        );
    }

    #[test]
    fn analytic_phase_is_continuous_along_frequency() {
        let p = LesoParams {
            alpha: 1e8,
            ..Tuning::default().leso
        };
        let c = analytic_curve(&p, 1e-4, 100.0, 600);
        assert!(c.windows(2).all(|w| (w[1].2 - w[0].2).abs() < 30.0));
        assert!(c[0].2.abs() < 10.0, "near 0° at low frequency: {}", c[0].2);
    }
}
