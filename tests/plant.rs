//! The physical plant against physics it must obey: energy, the static gain, the small-signal transfer
//! function (61), friction, the drive, the sensors and the human models.

use proptest::prelude::*;
use sead::plant::{HumanMotion, PlantState, Sea, SeaParams, SensorParams};

const DT: f64 = 1e-3;

fn frictionless() -> SeaParams {
    let mut p = SeaParams::default();
    p.friction.scale = 0.0;
    p
}

fn run(sea: &mut Sea, current_a: f64, seconds: f64) {
    for _ in 0..(seconds / DT).round() as usize {
        sea.step(current_a, DT);
    }
}

/// Puts energy in with a current pulse, then lets the drive's current decay to nothing.
fn excite(sea: &mut Sea) {
    run(sea, 1.0, 0.05);
    run(sea, 0.0, 0.03);
}

#[test]
fn without_damping_friction_or_human_rk4_conserves_energy_over_10_s() {
    let mut p = frictionless();
    p.motor_damping_nm_s_per_rad = 0.0;
    p.link.damping_nm_s_per_rad = 0.0;
    let mut sea = Sea::new(p, SensorParams::default(), HumanMotion::Free, 1);
    excite(&mut sea);
    let e0 = sea.stored_energy_j();
    assert!(e0 > 1e-3, "the pulse must put energy in, got {e0} J");
    let mut worst = 0.0f64;
    for _ in 0..10_000 {
        sea.step(0.0, DT);
        worst = worst.max((sea.stored_energy_j() - e0).abs() / e0);
    }
    assert!(worst < 1e-9, "relative energy drift {worst}");
}

#[test]
fn with_damping_and_friction_energy_never_increases() {
    let mut sea = Sea::new(
        SeaParams::default(),
        SensorParams::default(),
        HumanMotion::Free,
        1,
    );
    excite(&mut sea);
    let e_start = sea.stored_energy_j();
    let mut e_prev = e_start;
    for _ in 0..5_000 {
        sea.step(0.0, DT);
        let e = sea.stored_energy_j();
        assert!(
            e <= e_prev * (1.0 + 1e-12),
            "energy rose from {e_prev} to {e}"
        );
        e_prev = e;
    }
    assert!(
        e_prev < 0.5 * e_start,
        "damping must take energy out: {e_start} -> {e_prev}"
    );
}

#[test]
fn constant_current_gives_the_static_force_km_i_over_g() {
    let p = frictionless();
    let mut sea = Sea::new(p, SensorParams::default(), HumanMotion::Fixed, 1);
    let i = 1.3;
    run(&mut sea, i, 10.0);
    let expected = p.torque_constant_nm_per_a * i / p.screw_gain_m_per_rad();
    let s = sea.state();
    assert!(
        (s.force_n / expected - 1.0).abs() < 1e-6,
        "{} vs {expected}",
        s.force_n
    );
    assert_eq!(s.joint_angle_rad, 0.0);
    assert!((s.current_a - i).abs() < 1e-9);
}

/// Step response of b / (s² + a1 s + a2) to a torque step u0, delayed by the drive's lag τ_c.
fn second_order_step(p: &SeaParams, u0: f64, t: f64) -> f64 {
    let t = (t - p.drive.current_time_constant_s).max(0.0);
    let (b, a1, a2) = (p.force_model_b(), p.force_model_a1(), p.force_model_a2());
    let wn = a2.sqrt();
    let zeta = a1 / (2.0 * wn);
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    let decay = (-zeta * wn * t).exp();
    b * u0 / a2 * (1.0 - decay * ((wd * t).cos() + zeta * wn / wd * (wd * t).sin()))
}

#[test]
fn small_signal_force_response_matches_the_transfer_function_61() {
    let p = frictionless();
    let mut sea = Sea::new(p, SensorParams::default(), HumanMotion::Fixed, 1);
    let i = 0.2;
    let u0 = p.torque_constant_nm_per_a * i;
    let final_force = p.force_model_b() * u0 / p.force_model_a2();
    let (mut worst, mut peak, mut t_peak) = (0.0f64, 0.0f64, 0.0);
    for k in 1..=2000 {
        sea.step(i, DT);
        let t = k as f64 * DT;
        let f = sea.state().force_n;
        worst = worst.max((f - second_order_step(&p, u0, t)).abs());
        if f > peak {
            peak = f;
            t_peak = t;
        }
    }
    assert!(
        worst < 2e-3 * final_force,
        "max deviation {worst} N of {final_force} N"
    );
    // Natural frequency sqrt(a2) ≈ 13.7 rad/s and damping a1 / 2 sqrt(a2) ≈ 0.28 show in the first peak.
    let wn = p.force_model_a2().sqrt();
    let zeta = p.force_model_a1() / (2.0 * wn);
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    assert!(
        (t_peak - std::f64::consts::PI / wd).abs() < 3e-3,
        "peak at {t_peak} s"
    );
    let overshoot = peak / final_force - 1.0;
    let expected = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
    assert!(
        (overshoot - expected).abs() < 5e-3,
        "overshoot {overshoot} vs {expected}"
    );
}

#[test]
fn friction_opposes_motion_and_damps_the_step_response() {
    let overshoot = |p: SeaParams| {
        let mut sea = Sea::new(p, SensorParams::default(), HumanMotion::Fixed, 1);
        let mut peak = 0.0f64;
        for _ in 0..2000 {
            sea.step(1.0, DT);
            let s = sea.state();
            assert!(
                s.friction_torque_nm * s.motor_speed_rad_s >= 0.0,
                "friction pushes along the motion"
            );
            peak = peak.max(s.force_n);
        }
        let final_force = p.torque_constant_nm_per_a / p.screw_gain_m_per_rad();
        peak / final_force - 1.0
    };
    let without = overshoot(frictionless());
    let with = overshoot(SeaParams::default());
    assert!(
        with < 0.5 * without,
        "overshoot with friction {with}, without {without}"
    );
}

#[test]
fn the_drive_limits_and_lags_the_current() {
    let p = SeaParams::default();
    let limit = p.drive.current_limit_a;
    let tau = p.drive.current_time_constant_s;
    let mut sea = Sea::new(p, SensorParams::default(), HumanMotion::Fixed, 1);
    // One time constant after a step the current has covered 1 − 1/e of the way to the (clamped) command.
    sea.step(100.0, tau);
    let i1 = sea.state().current_a;
    assert!(
        (i1 / (limit * (1.0 - (-1.0f64).exp())) - 1.0).abs() < 1e-6,
        "i(τ) = {i1}"
    );
    for _ in 0..100 {
        sea.step(100.0, DT);
        assert!(sea.state().current_a <= limit + 1e-12);
    }
    assert!((sea.state().current_a - limit).abs() < 1e-9);
    run(&mut sea, -100.0, 0.1);
    assert!((sea.state().current_a + limit).abs() < 1e-9);
    // A non-finite command is treated as zero.
    run(&mut sea, f64::NAN, 0.1);
    let s = sea.state();
    assert!(s.current_a.abs() < 1e-9 && s.force_n.is_finite());
}

#[test]
fn a_positive_force_pulls_the_joint_toward_positive_angles() {
    let mut sea = Sea::new(
        frictionless(),
        SensorParams::default(),
        HumanMotion::Fixed,
        1,
    );
    run(&mut sea, 1.0, 2.0);
    assert!(sea.state().force_n > 50.0);
    sea.set_human(HumanMotion::Free);
    run(&mut sea, 1.0, 0.02);
    let s = sea.state();
    assert!(
        s.joint_speed_rad_s > 0.0 && s.joint_angle_rad > 0.0,
        "{s:?}"
    );
}

fn samples(seed: u64, n: usize) -> Vec<(i32, u16, u16)> {
    let mut sea = Sea::new(
        SeaParams::default(),
        SensorParams::default(),
        HumanMotion::Free,
        seed,
    );
    (0..n)
        .map(|k| {
            sea.step(if k < 200 { 2.0 } else { -1.0 }, DT);
            let s = sea.sample();
            (s.encoder_counts, s.spring_adc, s.joint_adc)
        })
        .collect()
}

#[test]
fn the_same_seed_gives_the_same_readings_and_another_seed_other_noise() {
    let a = samples(42, 500);
    assert_eq!(a, samples(42, 500));
    let b = samples(43, 500);
    assert_ne!(a, b);
    // Only the noise differs: the encoder (noise-free) agrees.
    assert!(a.iter().zip(&b).all(|(x, y)| x.0 == y.0));
}

#[test]
fn spring_adc_noise_has_the_configured_spread_around_the_true_reading() {
    let sensors = SensorParams {
        adc_noise_lsb: 2.0,
        ..SensorParams::default()
    };
    let mut sea = Sea::new(SeaParams::default(), sensors, HumanMotion::Fixed, 9);
    let n = 20_000;
    let readings: Vec<f64> = (0..n).map(|_| f64::from(sea.sample().spring_adc)).collect();
    let mean = readings.iter().sum::<f64>() / n as f64;
    let var = readings.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n as f64;
    // At rest the true reading is the offset; rounding adds 1/12 LSB² (Sheppard).
    assert!((mean - 2048.0).abs() < 0.06, "mean {mean}");
    let expected_sd = (4.0f64 + 1.0 / 12.0).sqrt();
    assert!(
        (var.sqrt() / expected_sd - 1.0).abs() < 0.03,
        "sd {}",
        var.sqrt()
    );
}

#[test]
fn noise_free_sensors_report_the_truth_within_one_step() {
    let sensors = SensorParams {
        adc_noise_lsb: 0.0,
        joint_pot_noise_lsb: 0.0,
        ..SensorParams::default()
    };
    let mut sea = Sea::new(
        SeaParams::default(),
        sensors,
        HumanMotion::Hold { q_rad: 0.3 },
        1,
    );
    for k in 0..3000 {
        sea.step(if k < 1500 { 1.5 } else { -0.5 }, DT);
        let raw = sea.sample();
        let s: PlantState = sea.state();
        let sp = sea.sensor_params();
        let k_l = sea.params().spring_stiffness_n_per_m;
        let force = sp.force_from_adc(raw.spring_adc, k_l);
        assert!((force - s.force_n).abs() <= 0.5 * k_l * sp.spring_pot_m_per_lsb + 1e-9);
        let q = sp.joint_angle_from_adc(raw.joint_adc);
        assert!((q - s.joint_angle_rad).abs() <= 0.5 * sp.joint_pot_rad_per_lsb + 1e-12);
        let theta = sp.motor_angle_from_counts(raw.encoder_counts);
        let count = 2.0 * std::f64::consts::PI / f64::from(sp.encoder_counts_per_rev);
        assert!(theta <= s.motor_angle_rad + 1e-12 && s.motor_angle_rad - theta < count);
    }
}

#[test]
fn the_fixed_joint_stays_at_zero_whatever_the_force() {
    let mut sea = Sea::new(
        SeaParams::default(),
        SensorParams::default(),
        HumanMotion::Free,
        1,
    );
    run(&mut sea, 2.0, 0.3);
    assert!(sea.state().joint_angle_rad.abs() > 1e-3);
    sea.set_human(HumanMotion::Fixed);
    for k in 0..2000 {
        sea.step(if k % 400 < 200 { 5.0 } else { -5.0 }, DT);
        let s = sea.state();
        assert_eq!((s.joint_angle_rad, s.joint_speed_rad_s), (0.0, 0.0));
    }
}

#[test]
fn hold_brings_the_joint_to_its_target() {
    let mut sea = Sea::new(
        frictionless(),
        SensorParams::default(),
        HumanMotion::Hold { q_rad: 0.3 },
        1,
    );
    run(&mut sea, 0.0, 8.0);
    let s = sea.state();
    assert!((s.joint_angle_rad - 0.3).abs() < 1e-3, "{s:?}");
    // With the motor unpowered and no friction the spring relaxes: nothing holds it deflected.
    assert!(s.force_n.abs() < 0.1);
}

#[test]
fn move_between_reaches_both_ends_during_each_dwell() {
    let (q_a, q_b) = (-0.2, 0.4);
    let motion = HumanMotion::MoveBetween {
        q_a_rad: q_a,
        q_b_rad: q_b,
        dwell_s: 1.5,
        move_s: 0.5,
    };
    let mut sea = Sea::new(frictionless(), SensorParams::default(), motion, 1);
    // Each end of a dwell: t = 1.5 (a), 3.5 (b), 5.5 (a), 7.5 (b).
    for (end_s, target) in [(1.5, q_a), (3.5, q_b), (5.5, q_a), (7.5, q_b)] {
        let left = end_s - sea.state().t_s - 0.001;
        run(&mut sea, 0.0, left);
        let q = sea.state().joint_angle_rad;
        assert!(
            (q - target).abs() < 0.02,
            "at {end_s} s: q = {q}, target {target}"
        );
    }
}

#[test]
fn push_release_pushes_holds_and_lets_go() {
    let motion = HumanMotion::PushRelease {
        q_rad: 0.4,
        push_s: 1.0,
        hold_s: 1.5,
        release_s: 1.5,
    };
    let mut sea = Sea::new(frictionless(), SensorParams::default(), motion, 1);
    for cycle in 0..2 {
        let t0 = 4.0 * cycle as f64;
        let left = t0 + 2.49 - sea.state().t_s;
        run(&mut sea, 0.0, left);
        let s = sea.state();
        assert!(
            (s.joint_angle_rad - 0.4).abs() < 0.02,
            "cycle {cycle}: {s:?}"
        );
        run(&mut sea, 0.0, 0.02);
        for _ in 0..1400 {
            sea.step(0.0, DT);
            assert_eq!(sea.state().human_torque_nm, 0.0, "released");
        }
    }
}

#[test]
fn invalid_parameters_are_refused_by_name() {
    let mut p = SeaParams::default();
    p.drive.current_limit_a = -1.0;
    let err = Sea::try_new(p, SensorParams::default(), HumanMotion::Fixed, 0).err();
    assert!(err.is_some_and(|e| e.to_string().contains("drive.current_limit_a")));
    let bad_human = HumanMotion::PushRelease {
        q_rad: 0.1,
        push_s: 0.0,
        hold_s: 1.0,
        release_s: 1.0,
    };
    let err = Sea::try_new(SeaParams::default(), SensorParams::default(), bad_human, 0).err();
    assert!(err.is_some_and(|e| e.to_string().contains("human.push_s")));
}

/// Final force after 1 s of a 3 Hz current sine (held per 1 ms) with `substeps` RK4 steps per period.
fn force_after_sine(substeps: u32, dt: f64) -> f64 {
    let p = SeaParams {
        substeps,
        ..frictionless()
    };
    let mut sea = Sea::new(
        p,
        SensorParams::default(),
        HumanMotion::Hold { q_rad: 0.1 },
        1,
    );
    let n = (1.0 / dt).round() as usize;
    for k in 0..n {
        let t = k as f64 * dt;
        sea.step(2.0 * (2.0 * std::f64::consts::PI * 3.0 * t).sin(), dt);
    }
    sea.state().force_n
}

#[test]
fn rk4_converges_at_fourth_order_in_the_sub_step() {
    let f4 = force_after_sine(4, DT);
    let f8 = force_after_sine(8, DT);
    let f16 = force_after_sine(16, DT);
    // Observed order log2((f4 - f8) / (f8 - f16)): 4 for RK4 (about 4.5 here, as the drive's fast current
    // mode is not yet asymptotic at 4 sub-steps); a first- or second-order scheme gives 1 or 2.
    let order = ((f4 - f8) / (f8 - f16)).log2();
    assert!((3.5..5.0).contains(&order), "observed order {order}");
    assert!(
        (f8 - f16).abs() < 1e-6,
        "sub-step error {} N",
        (f8 - f16).abs()
    );
}

#[test]
fn a_long_period_is_split_into_stable_sub_steps() {
    let p = SeaParams {
        substeps: 1,
        ..SeaParams::default()
    };
    let mut coarse = Sea::new(p, SensorParams::default(), HumanMotion::Fixed, 1);
    let mut fine = Sea::new(p, SensorParams::default(), HumanMotion::Fixed, 1);
    for _ in 0..100 {
        coarse.step(1.0, 0.02);
        for _ in 0..20 {
            fine.step(1.0, DT);
        }
    }
    let (a, b) = (coarse.state().force_n, fine.state().force_n);
    assert!(
        a.is_finite() && (a - b).abs() < 1e-3 * b.abs(),
        "{a} vs {b}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Whatever the commands and periods (huge, negative, NaN, zero), the state stays finite and the current
    /// within the drive's limit.
    #[test]
    fn any_command_sequence_keeps_the_state_finite_and_the_current_limited(
        cmds in proptest::collection::vec(
            prop_oneof![-1.0e6f64..1.0e6, Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
            1..200,
        ),
        dts in proptest::collection::vec(prop_oneof![1e-5f64..0.05, Just(0.0), Just(-1.0), Just(f64::NAN)], 1..200),
        free in any::<bool>(),
    ) {
        let human = if free { HumanMotion::Free } else { HumanMotion::Fixed };
        let mut sea = Sea::new(SeaParams::default(), SensorParams::default(), human, 5);
        let limit = sea.params().drive.current_limit_a;
        for (cmd, dt) in cmds.iter().zip(dts.iter().cycle()) {
            sea.step(*cmd, *dt);
            let s = sea.state();
            prop_assert!(s.current_a.abs() <= limit * (1.0 + 1e-12));
            for v in [s.t_s, s.force_n, s.motor_angle_rad, s.motor_speed_rad_s, s.joint_angle_rad,
                      s.joint_speed_rad_s, s.friction_torque_nm, s.human_torque_nm] {
                prop_assert!(v.is_finite());
            }
        }
    }
}
