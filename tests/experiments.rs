//! The paper's experiments as acceptance tests, on the simulated plant (the shorter `Quick` runs, so the
//! debug build stays fast; `sea-sim experiment NAME` runs the full ones).

use sead::control::{Gains, LesoParams};
use sead::experiments::{
    Length, Row, Setup, Tuning, bode, identify, interaction, plot, robustness, to_json, tracking,
};
use sead::plant::SeaParams;

fn rmse(rows: &[Row], name: &str, hz: f64) -> Vec<f64> {
    rows.iter()
        .filter_map(|r| match r {
            Row::Tracking {
                controller,
                task_hz,
                rmse_n,
                ..
            } if *controller == name && *task_hz == hz => Some(*rmse_n),
            _ => None,
        })
        .collect()
}

fn spread(v: &[f64]) -> f64 {
    let max = v.iter().cloned().fold(f64::MIN, f64::max);
    let min = v.iter().cloned().fold(f64::MAX, f64::min);
    max / min
}

#[test]
fn alpha_sweep_eeso_is_robust_across_four_decades_of_alpha0() {
    let rep = tracking::alpha_sweep(&Tuning::default(), 1, Length::Quick).unwrap();
    assert_eq!(rep.rows.len(), 16);
    for hz in tracking::TASK_HZ {
        let e = rmse(&rep.rows, "eeso-mffc", hz);
        let l = rmse(&rep.rows, "leso-mffc", hz);
        assert_eq!((e.len(), l.len()), (4, 4));
        // LESO degrades with α; by at least 3x at 0.3 Hz. At 3 Hz the screw friction floors its best case
        // (~15 N against 28.3 N for no tracking at all), see `without_screw_friction_...`.
        assert!(
            spread(&l) >= if hz < 1.0 { 3.0 } else { 1.5 },
            "LESO at {hz} Hz: {l:?}"
        );
        // One tuning: EESO at its worst α0 still beats LESO at its worst α.
        assert!(e.iter().cloned().fold(0.0, f64::max) < l.iter().cloned().fold(0.0, f64::max));
    }
}

#[test]
fn alpha_sweep_full_eeso_spread_within_1_2x_on_five_seeds_and_no_worse_than_before() {
    // Issue 10 on the full runs (`sea-sim experiment alpha-sweep --seed N`): max/min over α0 ≤ 1.2 at 0.3
    // and 3 Hz for noise seeds 1–5, and on seed 1 no α0 more than 5 % worse than before the α̂ update
    // changed (2.51/2.67/2.54/2.54 and 11.95/12.56/13.16/12.60 N for α0 = 1e4/1e6/1e7/1e8).
    let before = [[2.51, 2.67, 2.54, 2.54], [11.95, 12.56, 13.16, 12.60]];
    for seed in 1..=5 {
        let rep = tracking::alpha_sweep(&Tuning::default(), seed, Length::Full).unwrap();
        for (i, hz) in tracking::TASK_HZ.into_iter().enumerate() {
            let e = rmse(&rep.rows, "eeso-mffc", hz);
            assert!(spread(&e) <= 1.2, "EESO seed {seed} at {hz} Hz: {e:?}");
            if seed == 1 {
                for (now, was) in e.iter().zip(before[i]) {
                    assert!(
                        *now <= 1.05 * was,
                        "seed 1 at {hz} Hz: {e:?} vs {:?}",
                        before[i]
                    );
                }
            }
        }
    }
}

#[test]
fn tracking_eeso_beats_pid_fc_and_dobc_at_both_frequencies() {
    let rep = tracking::tracking(&Tuning::default(), 1, Length::Quick).unwrap();
    for hz in tracking::TASK_HZ {
        let e = rmse(&rep.rows, "eeso-mffc", hz)[0];
        let p = rmse(&rep.rows, "pid-fc", hz)[0];
        let d = rmse(&rep.rows, "dobc", hz)[0];
        assert!(e < p && e < d, "{hz} Hz: eeso {e} pid-fc {p} dobc {d}");
        assert_eq!(rmse(&rep.rows, "leso-mffc", hz).len(), 1);
    }
    let json = to_json("tracking", &rep.rows);
    assert_eq!(json["experiment"], "tracking");
    assert_eq!(json["results"].as_array().map(Vec::len), Some(8));
    assert!(
        json["results"][0].get("alpha").is_none(),
        "pid-fc has no alpha: {}",
        json["results"][0]
    );
    assert_eq!(json["results"][3]["controller"], "eeso-mffc");
    for row in json["results"].as_array().unwrap() {
        assert!(
            row["cmd_tv_nm_per_s"].as_f64().is_some_and(|v| v > 0.0),
            "{row}"
        );
        assert!(
            row["at_limit_pct"]
                .as_f64()
                .is_some_and(|v| (0.0..=100.0).contains(&v))
        );
    }
}

#[test]
fn robustness_rows_cover_every_law_and_task_with_the_issues_fields() {
    let rep = robustness::robustness(&Tuning::default(), 1, 2, Length::Quick).unwrap();
    assert_eq!(rep.rows.len(), 16);
    let json = to_json("robustness", &rep.rows);
    for row in json["results"].as_array().unwrap() {
        let keys: Vec<&str> = row
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        assert_eq!(
            keys,
            [
                "controller",
                "median_cmd_tv_nm_per_s",
                "median_rmse_n",
                "task",
                "unstable",
                "worst_rmse_n"
            ]
        );
    }
    for r in &rep.rows {
        let Row::Robustness {
            controller,
            task,
            median_rmse_n,
            worst_rmse_n,
            unstable,
            ..
        } = r
        else {
            panic!("robustness rows only");
        };
        if *unstable < 2 {
            assert!(median_rmse_n <= worst_rmse_n, "{controller} {task}");
        }
    }
    assert_eq!(rep.figures.len(), 1);
    assert_eq!(rep.figures[0].panels.len(), 4);
}

#[test]
fn robustness_plants_are_seeded_and_the_default_eeso_survives_two_extra_periods_of_delay() {
    use robustness::{Perturbation, RANGES, Task, run_one};
    use sead::control::ControllerKind;
    // The same seed draws the same plant; another seed another.
    assert_eq!(
        Perturbation::draw(7, &RANGES),
        Perturbation::draw(7, &RANGES)
    );
    assert_ne!(
        Perturbation::draw(7, &RANGES),
        Perturbation::draw(8, &RANGES)
    );
    let p = Perturbation {
        extra_delay: 2,
        ..Perturbation::nominal(1)
    };
    let ok = run_one(
        &Tuning::default(),
        ControllerKind::Eeso,
        Task::Tracking3,
        &p,
        Length::Quick,
    )
    .unwrap();
    assert!(!ok.unstable && ok.rmse_n < 20.0, "{ok:?}");
}

#[test]
fn identify_recovers_the_model_on_the_plant_with_friction() {
    let rep = identify::identify(1, Length::Quick).unwrap();
    let Row::Identify {
        b,
        a1,
        a2,
        b_true,
        a1_true,
        a2_true,
    } = rep.rows[0]
    else {
        panic!("identify returns one Identify row");
    };
    assert!((b / b_true - 1.0).abs() < 0.10, "b {b} vs {b_true}");
    assert!((a2 / a2_true - 1.0).abs() < 0.10, "a2 {a2} vs {a2_true}");
    assert!((a1 / a1_true - 1.0).abs() < 0.25, "a1 {a1} vs {a1_true}");
    // Against the paper's (61) as well.
    assert!(
        (b / 5.915e5 - 1.0).abs() < 0.10
            && (a2 / 188.36 - 1.0).abs() < 0.10
            && (a1 / 7.738 - 1.0).abs() < 0.25
    );
}

#[test]
fn impedance_eeso_rmse_is_at_most_a_third_of_pid_fc() {
    let rep = interaction::impedance(&Tuning::default(), 1, Length::Quick).unwrap();
    let get = |name: &str| {
        rep.rows
            .iter()
            .find_map(|r| match r {
                Row::Impedance {
                    controller,
                    rmse_n,
                    residual_deg,
                    cmd_tv_nm_per_s,
                    at_limit_pct,
                } if *controller == name => {
                    assert!(cmd_tv_nm_per_s.is_finite() && *cmd_tv_nm_per_s > 0.0);
                    assert!((0.0..=100.0).contains(at_limit_pct));
                    Some((*rmse_n, *residual_deg))
                }
                _ => None,
            })
            .unwrap()
    };
    let (e, e_res) = get("eeso-mffc");
    let (p, _) = get("pid-fc");
    let (_, d_res) = get("dobc");
    assert!(e <= p / 3.0, "eeso {e} pid-fc {p}");
    // DOBC's poor tracking lets the joint wander far from equilibrium; EESO-MFFC keeps it closer.
    assert!(e_res < d_res, "residual eeso {e_res} dobc {d_res} deg");
}

#[test]
fn zero_force_eeso_reflects_less_than_pid_fc_and_leso() {
    let rep = interaction::zero_force(&Tuning::default(), 1, Length::Quick).unwrap();
    assert_eq!(rep.rows.len(), 4);
    let rms = |name: &str| {
        rep.rows
            .iter()
            .find_map(|r| match r {
                Row::ZeroForce {
                    controller,
                    rms_force_n,
                    peak_force_n,
                    ..
                } if *controller == name => {
                    assert!(rms_force_n.is_finite() && *peak_force_n >= *rms_force_n);
                    Some(*rms_force_n)
                }
                _ => None,
            })
            .unwrap()
    };
    let (e, p, l) = (rms("eeso-mffc"), rms("pid-fc"), rms("leso-mffc"));
    // PID-FC's friction compensation on a noisy force derivative chatters (fig 12); LESO with α = 1e6 is
    // too sluggish for the human's motion. (DOBC, with the plant's exact nominal model, is still lower than
    // EESO-MFFC here: the paper's claim that EESO-MFFC is best does not hold on this plant.)
    assert!(e < p / 3.0, "eeso {e} pid-fc {p}");
    assert!(e < l, "eeso {e} leso {l}");
}

#[test]
fn without_screw_friction_leso_degrades_with_alpha_at_3_hz_too() {
    // At 3 Hz LESO-MFFC's best case is floored by the screw friction; on a frictionless plant its spread
    // over α = 1e6 … 1e8 is well above 3x, as at 0.3 Hz.
    let mut plant = SeaParams::default();
    plant.friction.scale = 0.0;
    let setup = Setup {
        plant,
        ..Setup::bench(1, tracking::duration_s(3.0, Length::Quick))
    };
    let leso = |alpha| {
        tracking::sine_run_on(
            Gains::Leso(LesoParams {
                alpha,
                ..LesoParams::default()
            }),
            3.0,
            &setup,
        )
        .unwrap()
        .0
    };
    let (good, bad) = (leso(1e6), leso(1e8));
    assert!(
        bad >= 3.0 * good,
        "frictionless LESO at 3 Hz: {good} vs {bad}"
    );
}

#[test]
fn bode_eeso_keeps_its_bandwidth_where_leso_loses_it() {
    let rep = bode::bode(&Tuning::default(), 1, Length::Quick).unwrap();
    let gain = |name: &str, alpha: f64, src: &str, f: f64| {
        rep.rows
            .iter()
            .find_map(|r| match r {
                Row::Bode {
                    controller,
                    alpha: a,
                    source,
                    freq_hz,
                    gain_db,
                    ..
                } if *controller == name && *a == alpha && *source == src && *freq_hz == f => {
                    Some(*gain_db)
                }
                _ => None,
            })
            .unwrap()
    };
    // (23): a large α/b cuts the bandwidth.
    assert!(
        gain("leso-mffc", 1e8, "analytic", 3.0) < gain("leso-mffc", 1e6, "analytic", 3.0) - 10.0
    );
    assert!(gain("leso-mffc", 1e8, "measured", 3.0) < -10.0);
    for a in [1e4, 1e6, 1e7, 1e8] {
        let g = gain("eeso-mffc", a, "measured", 3.0);
        assert!(g > -6.0, "EESO alpha0 {a:e} at 3 Hz: {g} dB");
    }
}

#[test]
fn telemetry_csv_becomes_a_figure_and_bad_csv_is_an_error() {
    let csv = "seq,t_s,force_n,ref_n,cmd_nm,alpha_hat\n0,0.000,0.1,0,0.001,1e6\n1,0.001,0.2,1,0.002,9e5\n";
    let fig = plot::telemetry_figure(csv, "t").unwrap();
    assert_eq!(fig.panels.len(), 3);
    assert_eq!(
        fig.panels[0].series[0].points,
        vec![(0.0, 0.0), (0.001, 1.0)]
    );
    assert_eq!(
        fig.panels[0].series[1].points,
        vec![(0.0, 0.1), (0.001, 0.2)]
    );
    assert!(plot::telemetry_figure("t_s,ref_n\n0,1\n", "t").is_err());
    assert!(
        plot::telemetry_figure("t_s,ref_n,force_n,cmd_nm,alpha_hat\n0,1,x,0,1\n", "t").is_err()
    );
    let dir = std::env::temp_dir().join(format!("sead-plot-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("t.svg");
    plot::write_svg(&fig, &out).unwrap();
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("polyline"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn smoothness_the_default_eeso_stays_off_the_torque_limit_where_the_old_update_chattered() {
    use sead::control::{AlphaAdaptation, EesoParams};
    use sead::experiments::smoothness::daemon_sine;
    let (now, _) = daemon_sine(Gains::Eeso(EesoParams::default()), 1, Length::Quick).unwrap();
    let before = Gains::Eeso(EesoParams {
        adaptation: AlphaAdaptation::LogNormalized {
            gamma: 150.0,
            nu: 500.0,
            highpass: 5.0,
        },
        ..EesoParams::default()
    });
    let (old, _) = daemon_sine(before, 1, Length::Quick).unwrap();
    assert_eq!(now.at_limit_pct, 0.0, "{now:?}");
    assert!(old.at_limit_pct > 0.0, "{old:?}");
    // 1.38 N when the plant took each command in the period it was computed; 1.77 N with the one-period
    // actuation delay a drive's synchronous RPDO has (the simulators and this experiment since issue 20).
    assert!(now.rmse_n <= 1.9, "{now:?}");
    assert!(
        now.cmd_tv_nm_per_s < 0.8 * old.cmd_tv_nm_per_s,
        "{now:?} vs {old:?}"
    );
}

#[test]
fn robustness_eeso_has_no_unstable_run_and_the_lowest_worst_case_in_tracking() {
    let rep = robustness::robustness(&Tuning::default(), 1, 8, Length::Quick).unwrap();
    let get = |law: &str, task: &str| {
        rep.rows
            .iter()
            .find_map(|r| match r {
                Row::Robustness {
                    controller,
                    task: t,
                    worst_rmse_n,
                    unstable,
                    ..
                } if *controller == law && *t == task => Some((*worst_rmse_n, *unstable)),
                _ => None,
            })
            .unwrap()
    };
    for task in ["tracking-0.3hz", "tracking-3hz", "zero-force", "impedance"] {
        assert_eq!(get("eeso-mffc", task).1, 0, "{task}");
    }
    for task in ["tracking-0.3hz", "tracking-3hz", "impedance"] {
        let e = get("eeso-mffc", task).0;
        for law in ["pid-fc", "dobc", "leso-mffc"] {
            assert!(
                e < get(law, task).0,
                "{task}: eeso {e} vs {law} {:?}",
                get(law, task)
            );
        }
    }
}
