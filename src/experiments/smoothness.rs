//! The daemon's run offline (issue 10): `sead --config config/sim.toml` tracks a 20 N, 0.5 Hz sine on the
//! clamped bench with the command limited to `limits.torque_nm` = 0.15 Nm; the issue measures force RMSE,
//! the command's total variation per second and the share of cycles at the limit over 15 s after start-up.
//! This runs the same on the experiment harness (no CAN, no per-mille quantization of the torque; the command
//! acts over the period before the next sample, as in the embedded lockstep simulator), so the
//! α̂ update can be compared in a fraction of a second; `scripts/daemon-smoothness.sh` measures the daemon
//! itself. Rows: every law at its default tuning (limit 0.15 Nm), then EESO-MFFC with each α̂ update.

use super::harness::{ExperimentError, Setup, Trace, Tuning, run};
use super::report::{Figure, Hue, Panel, Report, Row, Series};
use super::tracking::Length;
use crate::control::{
    AlphaAdaptation, Controller, ControllerKind, EesoParams, Gains, Mode, Trajectory,
};
use crate::plant::SensorParams;

/// The daemon's reference (config/sim.toml `[reference]`).
pub const AMPLITUDE_N: f64 = 20.0;
pub const HZ: f64 = 0.5;
/// config/sim.toml `limits.torque_nm`: the daemon overrides every law's limit with it.
pub const TORQUE_LIMIT_NM: f64 = 0.15;
/// The daemon script records after this much settling (s) ...
pub const SETTLE_S: f64 = 2.0;
/// ... for this long (s).
pub fn record_s(len: Length) -> f64 {
    if len == Length::Full { 15.0 } else { 4.0 }
}

/// The measured numbers of one run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Smooth {
    pub rmse_n: f64,
    pub cmd_tv_nm_per_s: f64,
    pub at_limit_pct: f64,
}

/// `gains` with the daemon's torque limit.
pub fn with_daemon_limit(gains: Gains) -> Gains {
    match gains {
        Gains::Eeso(p) => Gains::Eeso(EesoParams {
            torque_limit_nm: TORQUE_LIMIT_NM,
            ..p
        }),
        Gains::Leso(mut p) => {
            p.torque_limit_nm = TORQUE_LIMIT_NM;
            Gains::Leso(p)
        }
        Gains::PidFc(mut p) => {
            p.torque_limit_nm = TORQUE_LIMIT_NM;
            Gains::PidFc(p)
        }
        Gains::Dobc(mut p) => {
            p.torque_limit_nm = TORQUE_LIMIT_NM;
            Gains::Dobc(p)
        }
    }
}

/// The daemon's sine with `gains` (its limit replaced by the daemon's), metrics after `SETTLE_S`.
pub fn daemon_sine(
    gains: Gains,
    seed: u64,
    len: Length,
) -> Result<(Smooth, Trace), ExperimentError> {
    daemon_sine_with(gains, SensorParams::default(), seed, len)
}

/// `daemon_sine` with other sensors (e.g. a finer spring pot, to see what the resolution costs).
pub fn daemon_sine_with(
    gains: Gains,
    sensors: SensorParams,
    seed: u64,
    len: Length,
) -> Result<(Smooth, Trace), ExperimentError> {
    let mut c = Controller::new(with_daemon_limit(gains))?;
    let mut mode = Mode::Trajectory(
        Trajectory::Sine {
            offset: 0.0,
            amplitude: AMPLITUDE_N,
            hz: HZ,
        }
        .validate()?,
    );
    let setup = Setup {
        // One period, as the daemon's simulators and a drive with a synchronous RPDO act on a command.
        command_delay: 1,
        sensors,
        ..Setup::bench(seed, SETTLE_S + record_s(len))
    };
    let tr = run(&mut c, &mut mode, &setup)?;
    let m = Smooth {
        rmse_n: tr.rmse_from(SETTLE_S),
        cmd_tv_nm_per_s: tr.cmd_tv_nm_per_s_from(SETTLE_S),
        at_limit_pct: tr.at_limit_pct_from(SETTLE_S),
    };
    Ok((m, tr))
}

/// The α̂ updates compared on the daemon's run, by name: the default first.
pub fn eeso_variants() -> Vec<(String, EesoParams)> {
    let base = EesoParams::default();
    let mut v = vec![("default".to_string(), base)];
    let log_normalized = AlphaAdaptation::LogNormalized {
        gamma: 150.0,
        nu: 500.0,
        highpass: 5.0,
    };
    if base.adaptation != log_normalized {
        v.push((
            "log-normalized".into(),
            EesoParams {
                adaptation: log_normalized,
                ..base
            },
        ));
    }
    v
}

/// The tunings each law is swept over for the RMSE-vs-TV front (bandwidths of the MFFCs stay at ωc = 10,
/// ωo = 200: EESO over a frozen α̂ = α0 and its adaptation, LESO over α; PID-FC and DOBC over the bandwidth
/// of their pole placement on (61)).
pub fn front_tunings() -> Vec<(String, Gains)> {
    use crate::control::{DobcParams, LesoParams, NominalModel, PidFcParams};
    let mut v = Vec::new();
    for alpha in [3e4, 6e4, 8e4, 1e5, 2e5, 4e5, 6e5, 1e6] {
        v.push((
            format!("frozen α̂={alpha:.0e}"),
            Gains::Eeso(EesoParams {
                alpha0: alpha,
                adaptation: AlphaAdaptation::LogNormalized {
                    gamma: 0.0,
                    nu: 500.0,
                    highpass: 5.0,
                },
                ..EesoParams::default()
            }),
        ));
        v.push((
            format!("α={alpha:.0e}"),
            Gains::Leso(LesoParams {
                alpha,
                ..LesoParams::default()
            }),
        ));
    }
    for w in [5.0, 10.0, 15.0, 20.0, 30.0, 40.0] {
        let pid = PidFcParams::pole_placement(&NominalModel::default(), w);
        v.push((format!("ω={w}"), Gains::PidFc(pid)));
        v.push((
            format!("ω={w}"),
            Gains::Dobc(DobcParams {
                kp: pid.kp,
                ki: pid.ki,
                kd: pid.kd,
                ..DobcParams::default()
            }),
        ));
    }
    v
}

/// Every law over `front_tunings` on the daemon's run: (law, tuning, metrics), and an RMSE-vs-TV figure.
pub fn front(seed: u64, len: Length) -> Result<Report, ExperimentError> {
    let tunings = front_tunings();
    let results: Vec<Result<Smooth, ExperimentError>> = std::thread::scope(|scope| {
        let hs: Vec<_> = tunings
            .chunks(tunings.len().div_ceil(2))
            .map(|part| {
                scope.spawn(move || {
                    part.iter()
                        .map(|(_, g)| daemon_sine(*g, seed, len).map(|r| r.0))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        hs.into_iter()
            .flat_map(|h| {
                h.join()
                    .unwrap_or_else(|_| vec![Err(ExperimentError::RunPanicked)])
            })
            .collect()
    });
    let mut rep = Report::default();
    // What the spring pot's resolution costs: the defaults with a 4× finer pot (±2 mm, ±48 N, enough for the
    // 20 N sine; the same noise in LSB, so a quarter in N).
    let fine = SensorParams {
        spring_pot_m_per_lsb: SensorParams::default().spring_pot_m_per_lsb / 4.0,
        ..SensorParams::default()
    };
    let frozen = |alpha0| {
        Gains::Eeso(EesoParams {
            alpha0,
            adaptation: AlphaAdaptation::LogNormalized {
                gamma: 0.0,
                nu: 500.0,
                highpass: 5.0,
            },
            ..EesoParams::default()
        })
    };
    for (name, g) in [
        ("default, 4x finer pot", Gains::Eeso(EesoParams::default())),
        ("frozen α̂=6e4, 4x finer pot", frozen(6e4)),
        ("frozen α̂=1e5, 4x finer pot", frozen(1e5)),
        ("default, 4x finer pot", Gains::Leso(Default::default())),
        ("default, 4x finer pot", Gains::Dobc(Default::default())),
    ] {
        let (m, _) = daemon_sine_with(g, fine, seed, len)?;
        rep.rows.push(Row::Smoothness {
            controller: g.kind().name(),
            tuning: name.to_string(),
            rmse_n: m.rmse_n,
            cmd_tv_nm_per_s: m.cmd_tv_nm_per_s,
            at_limit_pct: m.at_limit_pct,
        });
    }
    let mut panel = Panel::empty("force RMSE (N)");
    for kind in ControllerKind::ALL {
        panel.series.push(
            Series::line(
                kind.name().to_uppercase(),
                Hue::Controller(kind),
                Vec::new(),
            )
            .with_stroke(super::report::Stroke::Markers),
        );
    }
    for ((name, g), m) in tunings.iter().zip(results) {
        let m = m?;
        rep.rows.push(Row::Smoothness {
            controller: g.kind().name(),
            tuning: name.clone(),
            rmse_n: m.rmse_n,
            cmd_tv_nm_per_s: m.cmd_tv_nm_per_s,
            at_limit_pct: m.at_limit_pct,
        });
        if let Some(s) = panel
            .series
            .iter_mut()
            .find(|s| s.hue == Hue::Controller(g.kind()))
        {
            s.points.push((m.cmd_tv_nm_per_s, m.rmse_n));
        }
    }
    rep.figures.push(Figure {
        name: "smoothness-front".into(),
        title: "RMSE vs command total variation over each law's tuning (daemon's run)".into(),
        x_label: "command total variation (Nm/s)".into(),
        log_x: true,
        columns: 1,
        panels: vec![panel],
    });
    Ok(rep)
}

/// The experiment: rows per law (defaults) and per EESO α̂ update; a figure of force, command and α̂.
pub fn smoothness(tuning: &Tuning, seed: u64, len: Length) -> Result<Report, ExperimentError> {
    let mut runs: Vec<(&'static str, String, Gains)> = ControllerKind::ALL
        .into_iter()
        .map(|k| (k.name(), "default".to_string(), tuning.gains(k)))
        .collect();
    for (name, p) in eeso_variants().into_iter().skip(1) {
        runs.push((ControllerKind::Eeso.name(), name, Gains::Eeso(p)));
    }
    let results: Vec<Result<(Smooth, Trace), ExperimentError>> = std::thread::scope(|scope| {
        let hs: Vec<_> = runs
            .iter()
            .map(|(_, _, g)| {
                let g = *g;
                scope.spawn(move || daemon_sine(g, seed, len))
            })
            .collect();
        hs.into_iter()
            .map(|h| h.join().unwrap_or(Err(ExperimentError::RunPanicked)))
            .collect()
    });
    let mut rep = Report::default();
    let mut force = Panel::empty("error F_d - F (N)");
    let mut command = Panel::empty("command u (Nm)");
    let mut alpha = Panel::empty("log10 α̂");
    for (i, ((controller, tuning_name, gains), res)) in runs.iter().zip(results).enumerate() {
        let (m, tr) = res?;
        rep.rows.push(Row::Smoothness {
            controller,
            tuning: tuning_name.clone(),
            rmse_n: m.rmse_n,
            cmd_tv_nm_per_s: m.cmd_tv_nm_per_s,
            at_limit_pct: m.at_limit_pct,
        });
        let hue = if tuning_name == "default" {
            Hue::Controller(gains.kind())
        } else {
            Hue::Plain(i)
        };
        let label = format!("{} {tuning_name}", controller.to_uppercase());
        let pts = |f: &dyn Fn(usize) -> f64| -> Vec<(f64, f64)> {
            (0..tr.t_s.len()).map(|k| (tr.t_s[k], f(k))).collect()
        };
        force.series.push(Series::line(
            label.clone(),
            hue,
            pts(&|k| tr.ref_n[k] - tr.measured_n[k]),
        ));
        command
            .series
            .push(Series::line(label.clone(), hue, pts(&|k| tr.cmd_nm[k])));
        if gains.kind() == ControllerKind::Eeso {
            alpha
                .series
                .push(Series::line(label, hue, pts(&|k| tr.alpha_hat[k].log10())));
        }
    }
    rep.figures.push(Figure {
        name: "smoothness".into(),
        title: format!(
            "The daemon's run offline: {AMPLITUDE_N} N, {HZ} Hz sine, |u| ≤ {TORQUE_LIMIT_NM} Nm"
        ),
        x_label: "t (s)".into(),
        log_x: false,
        columns: 1,
        panels: vec![force, command, alpha],
    });
    let front = front(seed, len)?;
    rep.rows.extend(front.rows);
    rep.figures.extend(front.figures);
    Ok(rep)
}
