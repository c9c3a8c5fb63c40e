//! The α̂ updates of EESO-MFFC side by side (issue 10): for each candidate, the daemon's run offline
//! (`smoothness`: RMSE, command TV, % at the limit), the α0 sweep of Table 2 on noise seeds 1 … 5 (largest
//! max/min spread over α0 at 0.3 and 3 Hz, and the largest RMSE ratio to the paper-tuned `LogNormalized`
//! update at the same α0, Hz and seed), and EESO-MFFC on the robustness experiment's plants (worst RMSE per
//! task, the zero-force median, unstable runs). This is how the default was chosen; the table in
//! `control::eeso`'s docs is its output.

use serde::Serialize;

use super::harness::{ExperimentError, Tuning};
use super::robustness::{self, Task};
use super::smoothness::daemon_sine;
use super::tracking::{self, ALPHAS, Length, TASK_HZ};
use crate::control::{AlphaAdaptation, ControllerKind, EesoParams, Gains};

/// The update the project shipped before issue 10 (the reference of the RMSE ratios).
pub const BEFORE: AlphaAdaptation = AlphaAdaptation::LogNormalized {
    gamma: 150.0,
    nu: 500.0,
    highpass: 5.0,
};

/// Noise seeds of the α0 sweep.
pub const SWEEP_SEEDS: [u64; 5] = [1, 2, 3, 4, 5];

/// One candidate's numbers.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Candidate {
    pub update: String,
    pub daemon_rmse_n: f64,
    pub daemon_cmd_tv_nm_per_s: f64,
    pub daemon_at_limit_pct: f64,
    /// Largest max/min RMSE over α0 of any seed, at 0.3 and at 3 Hz.
    pub spread_03: f64,
    pub spread_3: f64,
    /// Largest RMSE / RMSE of `BEFORE` over α0, Hz and seed.
    pub worst_ratio_to_before: f64,
    /// EESO-MFFC's worst RMSE on the robustness plants, per task (`Task::ALL` order).
    pub robust_worst_n: [f64; 4],
    pub zero_force_median_n: f64,
    pub unstable: usize,
    /// The α0 sweep's RMSE, [seed][Hz][α0] flattened.
    pub sweep_rmse_n: Vec<f64>,
}

/// The candidates compared, by name (each with the rest of `EesoParams::default`).
pub fn candidates() -> Vec<(String, EesoParams)> {
    let mut v: Vec<(String, AlphaAdaptation)> = vec![
        ("log-normalized (before)".to_string(), BEFORE),
        (
            "gradient (paper) γ=1e8".to_string(),
            AlphaAdaptation::Gradient { gamma: 1e8 },
        ),
    ];
    for (sigma, tau) in [(2.0, 5.0), (5.0, 5.0)] {
        v.push((
            format!("sigma-mod σ={sigma} τ={tau}"),
            AlphaAdaptation::SigmaMod {
                gamma: 150.0,
                nu: 500.0,
                highpass: 5.0,
                sigma,
                mean_tau_s: tau,
            },
        ));
    }
    for width in [1000.0, 2000.0, 3000.0] {
        v.push((
            format!("dead-zone δ={width}"),
            AlphaAdaptation::DeadZone {
                gamma: 150.0,
                nu: 500.0,
                highpass: 5.0,
                width,
            },
        ));
    }
    for (nu, drift, p_max, max_step, dead_zone) in [
        (1000.0, 0.01, 10.0, 0.05, 0.0),
        (500.0, 0.01, 1000.0, 0.3, 0.0),
        (500.0, 0.03, 1000.0, 0.3, 0.0),
        (700.0, 0.01, 1000.0, 0.3, 0.0),
        (500.0, 0.01, 1000.0, 0.5, 0.0),
        (500.0, 0.003, 1000.0, 0.3, 0.0),
        (1000.0, 0.003, 1000.0, 0.3, 0.0),
        (500.0, 0.01, 1000.0, 0.3, 500.0),
        (500.0, 0.01, 1000.0, 0.3, 1000.0),
        (500.0, 0.01, 1000.0, 0.3, 2000.0),
    ] {
        let dz = if dead_zone > 0.0 {
            format!(" δ={dead_zone}")
        } else {
            String::new()
        };
        v.push((
            format!("rls ν={nu} q={drift} P≤{p_max} step≤{max_step}{dz}"),
            AlphaAdaptation::Rls {
                nu,
                highpass: 5.0,
                drift,
                p_max,
                max_step,
                dead_zone,
            },
        ));
    }
    v.into_iter()
        .map(|(n, adaptation)| {
            (
                n,
                EesoParams {
                    adaptation,
                    ..EesoParams::default()
                },
            )
        })
        .collect()
}

fn sweep(eeso: EesoParams, len: Length) -> Result<Vec<f64>, ExperimentError> {
    // [seed][hz][alpha0] flattened.
    let mut out = Vec::new();
    for seed in SWEEP_SEEDS {
        for hz in TASK_HZ {
            for alpha0 in ALPHAS {
                let g = Gains::Eeso(EesoParams { alpha0, ..eeso });
                out.push(match tracking::sine_run(g, hz, seed, len) {
                    Ok((rmse, _)) => rmse,
                    Err(ExperimentError::Fault { .. }) => f64::NAN,
                    Err(e) => return Err(e),
                });
            }
        }
    }
    Ok(out)
}

fn spread(v: &[f64]) -> f64 {
    let max = v.iter().copied().fold(f64::MIN, f64::max);
    let min = v.iter().copied().fold(f64::MAX, f64::min);
    max / min
}

/// Measure one candidate; `before` is `sweep` of `BEFORE` (for the ratios).
pub fn measure(
    name: &str,
    eeso: EesoParams,
    before: &[f64],
    plants: usize,
    len: Length,
) -> Result<Candidate, ExperimentError> {
    let d = match daemon_sine(Gains::Eeso(eeso), 1, len) {
        Ok((d, _)) => d,
        Err(ExperimentError::Fault { .. }) => super::smoothness::Smooth {
            rmse_n: f64::NAN,
            cmd_tv_nm_per_s: f64::NAN,
            at_limit_pct: f64::NAN,
        },
        Err(e) => return Err(e),
    };
    let s = sweep(eeso, len)?;
    let n = ALPHAS.len();
    let (mut spread_03, mut spread_3) = (0.0f64, 0.0f64);
    for (i, chunk) in s.chunks(n).enumerate() {
        if i % 2 == 0 {
            spread_03 = spread_03.max(spread(chunk));
        } else {
            spread_3 = spread_3.max(spread(chunk));
        }
    }
    let worst_ratio = s
        .iter()
        .zip(before)
        .map(|(a, b)| a / b)
        .fold(0.0f64, f64::max);
    let tuning = Tuning {
        eeso,
        ..Tuning::default()
    };
    let mut robust_worst = [f64::NAN; 4];
    let mut zf = Vec::new();
    let mut unstable = 0;
    for k in 0..plants as u64 {
        let p = robustness::Perturbation::draw(1 + k, &robustness::RANGES);
        for (j, task) in Task::ALL.into_iter().enumerate() {
            let o = robustness::run_one(&tuning, ControllerKind::Eeso, task, &p, len)?;
            if o.unstable {
                unstable += 1;
                continue;
            }
            robust_worst[j] = if robust_worst[j].is_nan() {
                o.rmse_n
            } else {
                robust_worst[j].max(o.rmse_n)
            };
            if task == Task::ZeroForce {
                zf.push(o.rmse_n);
            }
        }
    }
    zf.sort_by(f64::total_cmp);
    let zero_force_median_n = match zf.len() {
        0 => f64::NAN,
        m if m % 2 == 1 => zf[m / 2],
        m => 0.5 * (zf[m / 2 - 1] + zf[m / 2]),
    };
    Ok(Candidate {
        update: name.to_string(),
        daemon_rmse_n: d.rmse_n,
        daemon_cmd_tv_nm_per_s: d.cmd_tv_nm_per_s,
        daemon_at_limit_pct: d.at_limit_pct,
        spread_03,
        spread_3,
        worst_ratio_to_before: worst_ratio,
        robust_worst_n: robust_worst,
        zero_force_median_n,
        unstable,
        sweep_rmse_n: s,
    })
}

/// Every candidate, two at a time on scoped threads.
pub fn compare(plants: usize, len: Length) -> Result<Vec<Candidate>, ExperimentError> {
    let before = sweep(
        EesoParams {
            adaptation: BEFORE,
            ..EesoParams::default()
        },
        len,
    )?;
    let cands = candidates();
    let before = &before;
    std::thread::scope(|scope| {
        let hs: Vec<_> = cands
            .chunks(cands.len().div_ceil(2))
            .map(|part| {
                scope.spawn(move || {
                    part.iter()
                        .map(|(n, a)| measure(n, *a, before, plants, len))
                        .collect::<Result<Vec<_>, _>>()
                })
            })
            .collect();
        let mut all = Vec::new();
        for h in hs {
            all.extend(h.join().unwrap_or(Err(ExperimentError::RunPanicked))?);
        }
        Ok(all)
    })
}
