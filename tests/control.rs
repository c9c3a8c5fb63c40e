//! Controller tests against a test plant of their own (the identified model (61) with the friction (62)),
//! plus unit and property tests of the observer, the estimator, the references and the hand-over.

use proptest::prelude::*;
use sead::control::eso::{Eso3, ZohObserver};
use sead::control::filters::Biquad;
use sead::control::*;

const T: f64 = 1e-3;

/// F'' = −a1 F' − a2 F + b (u − k_m i_f(F')), integrated in 10 sub-steps per period, the command applied one
/// period late like the real loop.
struct TestPlant {
    f: f64,
    df: f64,
    pending: f64,
    friction: bool,
}

impl TestPlant {
    fn new(friction: bool) -> Self {
        TestPlant {
            f: 0.0,
            df: 0.0,
            pending: 0.0,
            friction,
        }
    }

    fn step(&mut self, u: f64) {
        let m = NominalModel::default();
        let fr = FrictionModel::default();
        let h = T / 10.0;
        for _ in 0..10 {
            let uf = if self.friction {
                K_M_NM_PER_A * fr.current_a(self.df)
            } else {
                0.0
            };
            let acc = -m.a1 * self.df - m.a2 * self.f + m.b * (self.pending - uf);
            self.df += h * acc;
            self.f += h * self.df;
        }
        self.pending = u;
    }
}

/// Run `c` on the test plant for `secs` against `traj`; returns (RMSE over the last half, commands).
fn closed_loop(
    c: &mut dyn ForceController,
    traj: Trajectory,
    secs: f64,
    friction: bool,
) -> (f64, Vec<f64>) {
    let mut p = TestPlant::new(friction);
    let n = (secs / T) as usize;
    let mut us = Vec::with_capacity(n);
    let (mut sum, mut cnt) = (0.0, 0usize);
    for k in 0..n {
        let r = traj.eval(k as f64 * T);
        let u = c.step(p.f, &r, T).expect("finite closed loop");
        if k >= n / 2 {
            sum += (r.f - p.f).powi(2);
            cnt += 1;
        }
        us.push(u);
        p.step(u);
    }
    ((sum / cnt as f64).sqrt(), us)
}

const STEP: Trajectory = Trajectory::Step {
    from: 0.0,
    to: 30.0,
    t0: 0.1,
    rise: 0.3,
};

#[test]
fn zoh_design_matches_the_closed_form_current_estimator() {
    let (wo, dt) = (300.0, 1e-3);
    let m = ZohObserver::design(wo, dt).unwrap();
    let beta = (-wo * dt).exp();
    let l = [
        1.0 - beta.powi(3),
        1.5 * (1.0 - beta).powi(2) * (1.0 + beta) / dt,
        (1.0 - beta).powi(3) / (dt * dt),
    ];
    for (got, want) in m.l.iter().zip(l) {
        assert!(
            (got - want).abs() <= 1e-9 * want.abs().max(1.0),
            "l {got} vs {want}"
        );
    }
    let phi = [[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]];
    for (got, want) in m.phi.iter().flatten().zip(phi.iter().flatten()) {
        assert!((got - want).abs() < 1e-12);
    }
    assert!((m.gamma[0] - dt * dt / 2.0).abs() < 1e-12 && (m.gamma[1] - dt).abs() < 1e-12);
}

fn observe(disc: Discretization, wo: f64, dt: f64, secs: f64) -> Option<[f64; 3]> {
    let mut o = Eso3::new(wo, disc);
    let w = 3.0;
    let n = (secs / dt) as usize;
    for k in 0..n {
        let y = 5.0 * (w * k as f64 * dt).sin();
        if !o.update(y, 0.0, dt) {
            return None;
        }
    }
    Some(o.state())
}

#[test]
fn euler_and_zoh_agree_at_small_wo_t() {
    // ωo·T = 0.01.
    let (e, z) = (
        observe(Discretization::Euler, 100.0, 1e-4, 2.0),
        observe(Discretization::Zoh, 100.0, 1e-4, 2.0),
    );
    let (e, z) = (e.unwrap(), z.unwrap());
    // Signal scales: F ≈ 5, F' ≈ 15, F'' ≈ 45.
    for (i, scale) in [5.0, 15.0, 45.0].iter().enumerate() {
        assert!(
            (e[i] - z[i]).abs() < 0.02 * scale,
            "state {i}: euler {} zoh {}",
            e[i],
            z[i]
        );
    }
}

#[test]
fn zoh_stays_stable_where_euler_diverges() {
    // ωo·T = 2.5: the Euler error dynamics have |1 − ωo·T| > 1.
    let euler = observe(Discretization::Euler, 2500.0, 1e-3, 2.0);
    assert!(
        euler.is_none_or(|z| z[0].abs() > 1e6),
        "Euler should blow up: {euler:?}"
    );
    let zoh = observe(Discretization::Zoh, 2500.0, 1e-3, 2.0).unwrap();
    let t: f64 = 2.0 - 1e-3;
    assert!(
        (zoh[0] - 5.0 * (3.0 * t).sin()).abs() < 0.05,
        "zoh tracks F: {zoh:?}"
    );
}

#[test]
fn observer_converges_on_a_parabola_exactly() {
    // y = 2 + 3t + 4t²: the chain of integrators models it exactly, so the ZOH estimates converge to
    // (y, 3 + 8t, 8).
    let mut o = Eso3::new(200.0, Discretization::Zoh);
    let mut t = 0.0;
    for _ in 0..500 {
        assert!(o.update(2.0 + 3.0 * t + 4.0 * t * t, 0.0, T));
        t += T;
    }
    let t = t - T;
    let z = o.state();
    assert!((z[1] - (3.0 + 8.0 * t)).abs() < 1e-3, "rate {z:?}");
    assert!((z[2] - 8.0).abs() < 1e-2, "accel {z:?}");
}

#[test]
fn eeso_tracks_a_step_for_every_alpha0_with_one_tuning() {
    for alpha0 in [1e8, 1e7, 1e6, 1e4] {
        let mut c = EesoMffc::new(EesoParams {
            alpha0,
            ..EesoParams::default()
        })
        .unwrap();
        let (rmse, _) = closed_loop(&mut c, STEP, 4.0, true);
        // Friction makes it hunt around the 30 N set point by a few percent; it must not drift or diverge.
        assert!(rmse < 3.0, "alpha0 {alpha0:e}: rmse {rmse}");
        let a = c.estimates().alpha;
        assert!((1e3..=1e10).contains(&a), "alpha_hat {a}");
    }
}

#[test]
fn leso_with_a_good_alpha_tracks_and_a_huge_alpha_does_not() {
    let mut good = LesoMffc::new(LesoParams {
        alpha: 6e5,
        ..LesoParams::default()
    })
    .unwrap();
    let mut bad = LesoMffc::new(LesoParams {
        alpha: 1e8,
        ..LesoParams::default()
    })
    .unwrap();
    let traj = Trajectory::Sine {
        offset: 0.0,
        amplitude: 20.0,
        hz: 1.0,
    };
    let (rg, _) = closed_loop(&mut good, traj, 4.0, false);
    let (rb, _) = closed_loop(&mut bad, traj, 4.0, false);
    assert!(rg < 3.0 && rb > 3.0 * rg, "good {rg} bad {rb}");
}

#[test]
fn baselines_track_a_step() {
    let mut pid = PidFc::new(PidFcParams::default()).unwrap();
    let mut dobc = Dobc::new(DobcParams::default()).unwrap();
    let (rp, _) = closed_loop(&mut pid, STEP, 6.0, true);
    let (rd, _) = closed_loop(&mut dobc, STEP, 6.0, true);
    assert!(rp < 2.0, "pid {rp}");
    assert!(rd < 2.0, "dobc {rd}");
}

fn all_controllers() -> Vec<Controller> {
    ControllerKind::ALL
        .iter()
        .map(|k| Controller::new(Gains::default_for(*k)).unwrap())
        .collect()
}

#[test]
fn non_finite_input_is_a_fault_and_leaves_the_state_usable() {
    for mut c in all_controllers() {
        let r = Reference {
            f: 5.0,
            df: 0.0,
            ddf: 0.0,
        };
        c.step(1.0, &r, T).unwrap();
        let before = c.estimates();
        assert_eq!(
            c.step(f64::NAN, &r, T),
            Err(ControlFault::NonFinite("input")),
            "{:?}",
            c.kind()
        );
        let inf = Reference {
            f: f64::INFINITY,
            ..r
        };
        assert_eq!(c.step(1.0, &inf, T), Err(ControlFault::NonFinite("input")));
        assert_eq!(c.step(1.0, &r, 0.0), Err(ControlFault::BadPeriod));
        assert_eq!(c.step(1.0, &r, f64::NAN), Err(ControlFault::BadPeriod));
        assert_eq!(
            c.estimates(),
            before,
            "{:?} state changed by refused steps",
            c.kind()
        );
        assert!(c.step(1.0, &r, T).unwrap().is_finite());
    }
}

#[test]
fn parameters_are_validated_naming_the_field() {
    fn bad<P>(e: Result<P, ControlConfigError>) -> &'static str {
        match e {
            Err(ControlConfigError::Invalid { field, .. }) => field,
            _ => "accepted",
        }
    }
    assert_eq!(
        bad(EesoParams {
            wc: -1.0,
            ..EesoParams::default()
        }
        .validate()),
        "wc"
    );
    assert_eq!(
        bad(EesoParams {
            wo: f64::NAN,
            ..EesoParams::default()
        }
        .validate()),
        "wo"
    );
    assert_eq!(
        bad(EesoParams {
            alpha0: 10.0,
            ..EesoParams::default()
        }
        .validate()),
        "alpha0"
    );
    assert_eq!(
        bad(EesoParams {
            input_delay: 3,
            ..EesoParams::default()
        }
        .validate()),
        "input_delay"
    );
    let ad = AlphaAdaptation::LogNormalized {
        gamma: 1.0,
        nu: 0.0,
        highpass: 1.0,
    };
    assert_eq!(
        bad(EesoParams {
            adaptation: ad,
            ..EesoParams::default()
        }
        .validate()),
        "adaptation.nu"
    );
    assert_eq!(
        bad(LesoParams {
            alpha: 0.0,
            ..LesoParams::default()
        }
        .validate()),
        "alpha"
    );
    assert_eq!(
        bad(PidFcParams {
            torque_limit_nm: 0.0,
            ..PidFcParams::default()
        }
        .validate()),
        "torque_limit_nm"
    );
    let m = NominalModel {
        b: -1.0,
        ..NominalModel::default()
    };
    assert_eq!(
        bad(DobcParams {
            model: m,
            ..DobcParams::default()
        }
        .validate()),
        "model.b"
    );
    assert!(
        Controller::new(Gains::Eeso(EesoParams {
            wc: 0.0,
            ..EesoParams::default()
        }))
        .is_err()
    );
}

/// Largest step-to-step command change over a window of a run.
fn max_jump(us: &[f64]) -> f64 {
    us.windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn retune_and_switch_are_bumpless() {
    let traj = Trajectory::Sine {
        offset: 10.0,
        amplitude: 10.0,
        hz: 0.5,
    };
    for (from, to) in [
        (
            Gains::default_for(ControllerKind::Eeso),
            Gains::Eeso(EesoParams {
                wc: 25.0,
                ..EesoParams::default()
            }),
        ),
        (
            Gains::default_for(ControllerKind::Leso),
            Gains::Leso(LesoParams {
                alpha: 3e5,
                wc: 20.0,
                ..LesoParams::default()
            }),
        ),
        (
            Gains::default_for(ControllerKind::PidFc),
            Gains::default_for(ControllerKind::Eeso),
        ),
        (
            Gains::default_for(ControllerKind::Eeso),
            Gains::default_for(ControllerKind::Dobc),
        ),
    ] {
        let mut c = Controller::new(from).unwrap();
        let mut p = TestPlant::new(true);
        let mut us = Vec::new();
        for k in 0..3000 {
            if k == 2000 {
                c.retune(to).unwrap();
                assert_eq!(c.kind(), to.kind());
            }
            let u = c.step(p.f, &traj.eval(k as f64 * T), T).unwrap();
            us.push(u);
            p.step(u);
        }
        let normal = max_jump(&us[1500..2000]);
        let at_change = (us[2000] - us[1999]).abs();
        assert!(
            at_change <= 2.0 * normal + 1e-6,
            "{:?}->{:?}: jump {at_change} vs normal {normal}",
            from.kind(),
            to.kind()
        );
        // A cold start of the new law at the same instant would jump much more.
        let mut cold = Controller::new(to).unwrap();
        let cold_u = cold.step(p.f, &traj.eval(2.0), T).unwrap();
        assert!(
            (cold_u - us[1999]).abs() > at_change,
            "cold {cold_u} vs {}",
            us[1999]
        );
    }
}

#[test]
fn dobc_filters_settle_to_their_dc_gain() {
    let wq = 50.0;
    let mut q = Biquad::new([0.0, 0.0, wq * wq], [2.0 * 0.7 * wq, wq * wq]);
    q.settle(3.0, T);
    assert!((q.step(3.0, T) - 3.0).abs() < 1e-12);
    let mut q2 = Biquad::new([0.0, 0.0, wq * wq], [2.0 * 0.7 * wq, wq * wq]);
    let mut y = 0.0;
    for _ in 0..2000 {
        y = q2.step(3.0, T);
    }
    assert!((y - 3.0).abs() < 1e-9);
}

#[test]
fn names_round_trip() {
    for k in ControllerKind::ALL {
        assert_eq!(ControllerKind::from_name(k.name()), Some(k));
    }
    assert_eq!(ControllerKind::from_name("pid"), None);
}

#[test]
fn impedance_pulls_back_toward_equilibrium() {
    let p = ImpedanceParams {
        damping_nms_per_rad: 0.5,
        ..ImpedanceParams::default()
    };
    let r = p.reference(&JointState {
        q: 0.1,
        dq: 0.2,
        ddq: 0.0,
    });
    // K = 0.035 Nm/deg ≈ 2.005 Nm/rad, r = 0.05 m.
    let expected = -(2.0054 * 0.1 + 0.5 * 0.2) / 0.05;
    assert!((r.f - expected).abs() < 0.01, "{r:?}");
    assert!(r.df < 0.0);
}

#[test]
fn setpoint_filter_respects_its_limits_and_arrives() {
    let lim = PrefilterParams {
        bw: 40.0,
        rate_limit: 100.0,
        accel_limit: 3000.0,
    };
    let mut s = SetpointFilter::new(lim, 0.0).unwrap();
    s.set(50.0);
    let mut prev = s.current();
    for _ in 0..3000 {
        let r = s.step(T);
        assert!(
            r.df.abs() <= 100.0 + 1e-9 && r.ddf.abs() <= 3000.0 + 1e-9,
            "{r:?}"
        );
        // F_d' is the derivative of F_d (trapezoid).
        assert!(((r.f - prev.f) / T - 0.5 * (r.df + prev.df)).abs() < 1e-6);
        prev = r;
    }
    assert!((prev.f - 50.0).abs() < 1e-3 && prev.df.abs() < 1e-3);
    s.set(f64::NAN);
    assert_eq!(s.setpoint(), 50.0);
}

fn trajectories() -> impl Strategy<Value = Trajectory> {
    prop_oneof![
        (-50.0..50.0f64, -50.0..50.0f64, 0.0..1.0f64, 0.05..2.0f64)
            .prop_map(|(from, to, t0, rise)| Trajectory::Step { from, to, t0, rise }),
        (-20.0..20.0f64, 0.0..40.0f64, 0.0..5.0f64).prop_map(|(offset, amplitude, hz)| {
            Trajectory::Sine {
                offset,
                amplitude,
                hz,
            }
        }),
        (0.0..40.0f64, 0.0..2.0f64, 0.0..6.0f64, 0.5..10.0f64).prop_map(
            |(amplitude, f0_hz, f1_hz, duration)| {
                Trajectory::Chirp {
                    offset: 0.0,
                    amplitude,
                    f0_hz,
                    f1_hz,
                    duration,
                }
            }
        ),
    ]
}

fn adaptations() -> impl Strategy<Value = AlphaAdaptation> {
    prop_oneof![
        (0.0..1e6f64).prop_map(|gamma| AlphaAdaptation::Gradient { gamma }),
        (0.0..2000.0f64, 1.0..1e4f64, 0.0..50.0f64).prop_map(|(gamma, nu, highpass)| {
            AlphaAdaptation::LogNormalized {
                gamma,
                nu,
                highpass,
            }
        }),
        (
            0.0..2000.0f64,
            1.0..1e4f64,
            0.0..50.0f64,
            0.0..50.0f64,
            0.01..100.0f64
        )
            .prop_map(|(gamma, nu, highpass, sigma, mean_tau_s)| {
                AlphaAdaptation::SigmaMod {
                    gamma,
                    nu,
                    highpass,
                    sigma,
                    mean_tau_s,
                }
            }),
        rls_params(),
        (0.0..2000.0f64, 1.0..1e4f64, 0.0..50.0f64, 0.0..1e4f64).prop_map(
            |(gamma, nu, highpass, width)| AlphaAdaptation::DeadZone {
                gamma,
                nu,
                highpass,
                width,
            }
        ),
    ]
}

fn rls_params() -> impl Strategy<Value = AlphaAdaptation> {
    (
        1.0..1e4f64,
        0.0..50.0f64,
        0.0..10.0f64,
        1e-3..1e4f64,
        1e-3..1.0f64,
        0.0..3000.0f64,
    )
        .prop_map(
            |(nu, highpass, drift, p_max, max_step, dead_zone)| AlphaAdaptation::Rls {
                nu,
                highpass,
                drift,
                p_max,
                max_step,
                dead_zone,
            },
        )
}

/// Largest |Δ ln α̂| between consecutive samples.
fn largest_log_step(alphas: &[f64]) -> f64 {
    alphas
        .windows(2)
        .map(|w| (w[1] / w[0]).ln().abs())
        .fold(0.0, f64::max)
}

#[test]
fn without_excitation_the_rls_update_keeps_alpha_hat_still() {
    // A constant command carries no information on α (the high-passed regressor is zero): α̂ must not
    // move, however large the (constant) prediction error, while the gradient-type updates are free to.
    let mut c = EesoMffc::new(EesoParams::default()).unwrap();
    let r = Reference {
        f: 10.0,
        df: 0.0,
        ddf: 0.0,
    };
    // Settle on a force that never moves: the command goes to the limit and stays (constant u).
    let mut alphas = Vec::new();
    for _ in 0..3000 {
        c.step(0.0, &r, T).unwrap();
        alphas.push(c.estimates().alpha);
    }
    let late = &alphas[1000..];
    assert!(
        late.iter().all(|a| *a == late[0]),
        "alpha_hat moved without excitation: {} .. {}",
        late.iter().cloned().fold(f64::MAX, f64::min),
        late.iter().cloned().fold(0.0, f64::max)
    );
}

#[test]
fn the_default_alpha_update_is_rls_and_the_papers_gradient_is_kept() {
    assert!(matches!(
        EesoParams::default().adaptation,
        AlphaAdaptation::Rls { .. }
    ));
    let p = EesoParams {
        adaptation: AlphaAdaptation::Gradient { gamma: 1e3 },
        ..EesoParams::default()
    };
    let (rmse, _) = closed_loop(&mut EesoMffc::new(p).unwrap(), STEP, 2.0, false);
    assert!(rmse.is_finite());
    let bad = AlphaAdaptation::Rls {
        nu: 500.0,
        highpass: 5.0,
        drift: 0.01,
        p_max: 0.0,
        max_step: 0.3,
        dead_zone: 0.0,
    };
    assert!(
        EesoParams {
            adaptation: bad,
            ..EesoParams::default()
        }
        .validate()
        .is_err()
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn trajectory_derivatives_match_finite_differences(tr in trajectories(), t in 0.0..10.0f64) {
        let tr = tr.validate().unwrap();
        let h = 1e-6;
        let (a, b, c) = (tr.eval(t - h), tr.eval(t), tr.eval(t + h));
        let scale = 1.0 + b.df.abs() + b.ddf.abs();
        // Step and chirp have kinks in F_d'' at their ends; skip samples straddling them.
        let smooth = (c.ddf - a.ddf).abs() < 1e-3 * (1.0 + b.ddf.abs()) + 1e3 * h;
        prop_assume!(smooth);
        prop_assert!(((c.f - a.f) / (2.0 * h) - b.df).abs() < 1e-4 * scale);
        prop_assert!(((c.df - a.df) / (2.0 * h) - b.ddf).abs() < 1e-3 * scale);
    }

    #[test]
    fn projection_and_limits_hold_for_any_signals(
        alpha0 in 1e3..1e9f64,
        adaptation in adaptations(),
        forces in proptest::collection::vec(-200.0..200.0f64, 50..300),
        refs in proptest::collection::vec((-200.0..200.0f64, -1e4..1e4f64, -1e6..1e6f64), 50..300),
        limit in 0.01..0.5f64,
    ) {
        let p = EesoParams { alpha0, adaptation, torque_limit_nm: limit, ..EesoParams::default() };
        let mut c = EesoMffc::new(p).unwrap();
        for (f, (rf, rdf, rddf)) in forces.iter().zip(&refs) {
            let r = Reference { f: *rf, df: *rdf, ddf: *rddf };
            // Finite inputs of this size never overflow: every step must give a limited command.
            let u = c.step(*f, &r, T);
            prop_assert!(matches!(u, Ok(u) if u.is_finite() && u.abs() <= limit), "{:?}", u);
            let a = c.estimates().alpha;
            prop_assert!(a >= p.alpha_low && a <= p.alpha_high, "alpha_hat {}", a);
        }
    }

    #[test]
    fn rls_steps_are_bounded_and_alpha_hat_stays_projected(
        alpha0 in 1e3..1e9f64,
        adaptation in rls_params(),
        forces in proptest::collection::vec(-200.0..200.0f64, 50..300),
        refs in proptest::collection::vec((-200.0..200.0f64, -1e4..1e4f64, -1e6..1e6f64), 50..300),
    ) {
        let AlphaAdaptation::Rls { max_step, .. } = adaptation else { unreachable!() };
        let p = EesoParams { alpha0, adaptation, ..EesoParams::default() };
        let mut c = EesoMffc::new(p).unwrap();
        let mut alphas = vec![c.estimates().alpha];
        for (f, (rf, rdf, rddf)) in forces.iter().zip(&refs) {
            let r = Reference { f: *rf, df: *rdf, ddf: *rddf };
            prop_assert!(c.step(*f, &r, T).is_ok());
            let a = c.estimates().alpha;
            prop_assert!(a >= p.alpha_low && a <= p.alpha_high, "alpha_hat {}", a);
            alphas.push(a);
        }
        // One sample moves ln α̂ by at most max_step (a projection only shortens a step).
        prop_assert!(largest_log_step(&alphas) <= max_step * (1.0 + 1e-9), "{}", largest_log_step(&alphas));
    }

    #[test]
    fn every_controller_stays_within_its_limit(
        kind in prop_oneof![Just(ControllerKind::Eeso), Just(ControllerKind::Leso), Just(ControllerKind::PidFc), Just(ControllerKind::Dobc)],
        forces in proptest::collection::vec(-1e4..1e4f64, 20..200),
        target in -1e4..1e4f64,
    ) {
        let mut c = Controller::new(Gains::default_for(kind)).unwrap();
        let lim = 5.0 * K_M_NM_PER_A;
        for f in forces {
            let u = c.step(f, &Reference { f: target, df: 0.0, ddf: 0.0 }, T);
            prop_assert!(matches!(u, Ok(u) if u.is_finite() && u.abs() <= lim + 1e-15), "{:?}", u);
        }
    }

    #[test]
    fn friction_model_is_odd_and_opposes_nothing_at_rest(v in -1e3..1e3f64) {
        let f = FrictionModel::default();
        prop_assert!((f.current_a(v) + f.current_a(-v)).abs() < 1e-12);
        prop_assert!(f.current_a(v) * v >= 0.0);
        prop_assert_eq!(f.current_a(0.0), 0.0);
    }
}
