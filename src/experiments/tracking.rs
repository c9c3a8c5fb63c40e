//! Sinusoidal force tracking on the clamped bench: Table 2 (`alpha_sweep`, LESO-MFFC with α and EESO-MFFC
//! with α0 in {1e4, 1e6, 1e7, 1e8}) and figs 10-11 (`tracking`, the four controllers at 0.3 and 3 Hz).

use super::harness::{ExperimentError, Setup, Trace, Tuning, run};
use super::report::{Figure, Hue, Panel, Report, Row, Series};
use crate::control::{Controller, ControllerKind, EesoParams, Gains, LesoParams, Mode, Trajectory};

/// The two task frequencies of the paper (Hz).
pub const TASK_HZ: [f64; 2] = [0.3, 3.0];
/// The α / α0 values of Table 2.
pub const ALPHAS: [f64; 4] = [1e4, 1e6, 1e7, 1e8];
/// Sine amplitude of the tracking task (N) about zero force.
pub const AMPLITUDE_N: f64 = 40.0;

/// How long to run: `full` is what the CLI reports; `quick` keeps debug-build tests short.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Length {
    Full,
    Quick,
}

/// Run time (s) of a task: three periods at 0.3 Hz, twelve at 3 Hz (plus the shorter quick variant).
pub fn duration_s(hz: f64, len: Length) -> f64 {
    let periods = match len {
        Length::Full => 3.0,
        Length::Quick => 2.0,
    };
    if hz < 1.0 {
        periods / hz
    } else {
        4.0 * periods / hz
    }
}

/// RMSE (N) over the whole run, transient included, and the trace.
pub fn sine_run(
    gains: Gains,
    hz: f64,
    seed: u64,
    len: Length,
) -> Result<(f64, Trace), ExperimentError> {
    sine_run_on(gains, hz, &Setup::bench(seed, duration_s(hz, len)))
}

/// `sine_run` on another bench (e.g. a plant without friction), for `setup.duration_s`.
pub fn sine_run_on(gains: Gains, hz: f64, setup: &Setup) -> Result<(f64, Trace), ExperimentError> {
    let mut c = Controller::new(gains)?;
    let mut mode = Mode::Trajectory(Trajectory::Sine {
        offset: 0.0,
        amplitude: AMPLITUDE_N,
        hz,
    });
    let tr = run(&mut c, &mut mode, setup)?;
    Ok((tr.rmse_from(0.0), tr))
}

/// Force (with the reference), error and command panels, plus log10 α̂ for the EESO; one run per `(label, hue, trace)`.
fn time_figure(
    name: String,
    title: String,
    runs: &[(String, Hue, &Trace)],
    with_alpha: bool,
) -> Figure {
    let mut force = Panel::empty("force (N)");
    let mut error = Panel::empty("error F_d - F (N)");
    let mut command = Panel::empty("command u (Nm)");
    let mut alpha = Panel::empty("log10 α̂ (α̂ in N/(Nm s²))");
    if let Some((_, _, first)) = runs.first() {
        force.series.push(Series::line(
            "reference F_d",
            Hue::Reference,
            first
                .t_s
                .iter()
                .copied()
                .zip(first.ref_n.iter().copied())
                .collect(),
        ));
    }
    for (label, hue, tr) in runs {
        force.series.push(Series::line(
            label.clone(),
            *hue,
            tr.t_s
                .iter()
                .copied()
                .zip(tr.force_n.iter().copied())
                .collect(),
        ));
        error.series.push(Series::line(
            label.clone(),
            *hue,
            tr.t_s
                .iter()
                .zip(tr.ref_n.iter().zip(&tr.measured_n))
                .map(|(t, (r, f))| (*t, r - f))
                .collect(),
        ));
        command.series.push(Series::line(
            label.clone(),
            *hue,
            tr.t_s
                .iter()
                .copied()
                .zip(tr.cmd_nm.iter().copied())
                .collect(),
        ));
        alpha.series.push(Series::line(
            label.clone(),
            *hue,
            tr.t_s
                .iter()
                .zip(&tr.alpha_hat)
                .map(|(t, a)| (*t, a.log10()))
                .collect(),
        ));
    }
    let mut panels = vec![force, error, command];
    if with_alpha {
        panels.push(alpha);
    }
    Figure {
        name,
        title,
        x_label: "t (s)".into(),
        log_x: false,
        columns: 1,
        panels,
    }
}

/// `sine_run` of each law on its own thread: the runs share nothing, so an experiment takes the wall time
/// of its slowest run on a machine with as many cores. Results come back in the order given.
fn sine_runs(
    gains: &[Gains],
    hz: f64,
    seed: u64,
    len: Length,
) -> Result<Vec<(f64, Trace)>, ExperimentError> {
    std::thread::scope(|scope| {
        let runs: Vec<_> = gains
            .iter()
            .map(|&g| scope.spawn(move || sine_run(g, hz, seed, len)))
            .collect();
        runs.into_iter()
            .map(|h| h.join().unwrap_or(Err(ExperimentError::RunPanicked)))
            .collect()
    })
}

/// Table 2.
pub fn alpha_sweep(tuning: &Tuning, seed: u64, len: Length) -> Result<Report, ExperimentError> {
    let mut rep = Report::default();
    for hz in TASK_HZ {
        for kind in [ControllerKind::Leso, ControllerKind::Eeso] {
            let mut traces = Vec::new();
            let symbol = if kind == ControllerKind::Eeso {
                "α0"
            } else {
                "α"
            };
            let gains = ALPHAS.map(|alpha| {
                if kind == ControllerKind::Eeso {
                    Gains::Eeso(EesoParams {
                        alpha0: alpha,
                        ..tuning.eeso
                    })
                } else {
                    Gains::Leso(LesoParams {
                        alpha,
                        ..tuning.leso
                    })
                }
            });
            let results = sine_runs(&gains, hz, seed, len)?;
            for (alpha, (rmse_n, tr)) in ALPHAS.into_iter().zip(results) {
                rep.rows.push(Row::Tracking {
                    controller: kind.name(),
                    alpha: Some(alpha),
                    task_hz: hz,
                    rmse_n,
                    cmd_tv_nm_per_s: tr.cmd_tv_nm_per_s_from(0.0),
                    at_limit_pct: tr.at_limit_pct_from(0.0),
                });
                traces.push((format!("{symbol} = {alpha:.0e}"), Hue::Alpha(alpha), tr));
            }
            let runs: Vec<(String, Hue, &Trace)> =
                traces.iter().map(|(l, h, t)| (l.clone(), *h, t)).collect();
            rep.figures.push(time_figure(
                format!("alpha-sweep-{}-{hz}hz", kind.name()),
                format!(
                    "{} tracking a {AMPLITUDE_N} N, {hz} Hz sine, {symbol} swept",
                    kind.name().to_uppercase()
                ),
                &runs,
                kind == ControllerKind::Eeso,
            ));
        }
    }
    Ok(rep)
}

/// Figs 10-11: every controller with its default tuning (LESO-MFFC with the well-chosen α = 1e6).
pub fn tracking(tuning: &Tuning, seed: u64, len: Length) -> Result<Report, ExperimentError> {
    let mut rep = Report::default();
    for hz in TASK_HZ {
        let mut traces = Vec::new();
        let gains = ControllerKind::ALL.map(|kind| tuning.gains(kind));
        let results = sine_runs(&gains, hz, seed, len)?;
        for ((kind, gains), (rmse_n, tr)) in ControllerKind::ALL.into_iter().zip(gains).zip(results)
        {
            let alpha = match gains {
                Gains::Eeso(p) => Some(p.alpha0),
                Gains::Leso(p) => Some(p.alpha),
                _ => None,
            };
            rep.rows.push(Row::Tracking {
                controller: kind.name(),
                alpha,
                task_hz: hz,
                rmse_n,
                cmd_tv_nm_per_s: tr.cmd_tv_nm_per_s_from(0.0),
                at_limit_pct: tr.at_limit_pct_from(0.0),
            });
            traces.push((kind.name().to_uppercase(), Hue::Controller(kind), tr));
        }
        let runs: Vec<(String, Hue, &Trace)> =
            traces.iter().map(|(l, h, t)| (l.clone(), *h, t)).collect();
        rep.figures.push(time_figure(
            format!("tracking-{hz}hz"),
            format!("Force tracking of a {AMPLITUDE_N} N, {hz} Hz sine, default tunings"),
            &runs,
            false,
        ));
    }
    Ok(rep)
}
