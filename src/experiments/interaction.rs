//! Human-in-the-loop experiments: zero-force control while the operator moves the joint between two
//! positions (fig 12), and joint impedance F_d = −K q / r (64, K = 0.035 Nm/deg) while the operator pushes
//! the joint away and releases it (fig 13).

use super::harness::{ExperimentError, Setup, Trace, Tuning, run};
use super::report::{Figure, Hue, Panel, Report, Row, Series};
use super::tracking::Length;
use crate::control::{Controller, ControllerKind, ImpedanceParams, Mode};
use crate::plant::{HumanMotion, SeaParams, SensorParams};

const DEG: f64 = core::f64::consts::PI / 180.0;

/// Operator moves the joint between 0° and 40° in 1 s, dwelling 0.5 s. The first dwell is where the joint
/// rests at start-up: a first target away from it would be a step of the hand (about 7 Nm on the joint) that
/// no operator makes and no controller can follow within the torque limit.
pub const MOVE: HumanMotion = HumanMotion::MoveBetween {
    q_a_rad: 0.0,
    q_b_rad: 40.0 * DEG,
    dwell_s: 0.5,
    move_s: 1.0,
};

/// Operator pushes the joint to 20° in 0.8 s, holds 0.5 s, releases for 2 s.
pub const PUSH: HumanMotion = HumanMotion::PushRelease {
    q_rad: 20.0 * DEG,
    push_s: 0.8,
    hold_s: 0.5,
    release_s: 2.0,
};

fn setup(human: HumanMotion, seed: u64, duration_s: f64) -> Setup {
    Setup {
        plant: SeaParams::default(),
        sensors: SensorParams::default(),
        human,
        seed,
        duration_s,
        command_delay: 1,
    }
}

fn series(label: String, hue: Hue, tr: &Trace, f: impl Fn(usize) -> f64) -> Series {
    Series::line(
        label,
        hue,
        (0..tr.t_s.len()).map(|k| (tr.t_s[k], f(k))).collect(),
    )
}

/// One controller's force, command and joint angle, added to the panels of figs 12 and 13.
fn add_traces(
    force: &mut Panel,
    command: &mut Panel,
    joint: &mut Panel,
    kind: ControllerKind,
    tr: &Trace,
) {
    let (label, hue) = (kind.name().to_uppercase(), Hue::Controller(kind));
    force
        .series
        .push(series(label.clone(), hue, tr, |k| tr.force_n[k]));
    command
        .series
        .push(series(label.clone(), hue, tr, |k| tr.cmd_nm[k]));
    joint
        .series
        .push(series(label, hue, tr, |k| tr.joint_rad[k] / DEG));
}

/// Figs 12 and 13: panels against time, stacked.
fn figure(name: &str, title: &str, panels: Vec<Panel>) -> Figure {
    Figure {
        name: name.into(),
        title: title.into(),
        x_label: "t (s)".into(),
        log_x: false,
        columns: 1,
        panels,
    }
}

/// Run time of the zero-force experiment (s): two moves there and back, one in the quick variant.
pub fn zero_force_duration_s(len: Length) -> f64 {
    if len == Length::Full { 6.0 } else { 3.0 }
}

/// Run time of the impedance experiment (s): two push-release cycles (3.3 s each), one in the quick variant.
pub fn impedance_duration_s(len: Length) -> f64 {
    if len == Length::Full { 6.6 } else { 3.3 }
}

/// Fig 12: reflected force while the operator moves the joint.
pub fn zero_force(tuning: &Tuning, seed: u64, len: Length) -> Result<Report, ExperimentError> {
    let duration = zero_force_duration_s(len);
    let mut rep = Report::default();
    let mut force = Panel::empty("force F (N)");
    let mut command = Panel::empty("command u (Nm)");
    let mut joint = Panel::empty("joint angle q (deg)");
    for kind in ControllerKind::ALL {
        let mut c = Controller::new(tuning.gains(kind))?;
        let tr = run(&mut c, &mut Mode::ZeroForce, &setup(MOVE, seed, duration))?;
        // As measured by the spring sensor, like the paper's fig 12.
        let n = tr.measured_n.len().max(1) as f64;
        let rms = (tr.measured_n.iter().map(|f| f * f).sum::<f64>() / n).sqrt();
        let peak = tr.measured_n.iter().fold(0.0f64, |m, f| m.max(f.abs()));
        rep.rows.push(Row::ZeroForce {
            controller: kind.name(),
            rms_force_n: rms,
            peak_force_n: peak,
            cmd_tv_nm_per_s: tr.cmd_tv_nm_per_s_from(0.0),
            at_limit_pct: tr.at_limit_pct_from(0.0),
        });
        add_traces(&mut force, &mut command, &mut joint, kind, &tr);
    }
    rep.figures.push(figure(
        "zero-force",
        "Zero-force control, operator moving the joint between 0° and 40°",
        vec![force, command, joint],
    ));
    Ok(rep)
}

/// The last part of the final release over which the joint's residual swing is measured (s).
const RESIDUAL_WINDOW_S: f64 = 0.5;

/// Fig 13: impedance control, push and release; RMSE of force tracking and the joint's largest |q| over the
/// last `RESIDUAL_WINDOW_S` of the final release (how far it still is from equilibrium).
pub fn impedance(tuning: &Tuning, seed: u64, len: Length) -> Result<Report, ExperimentError> {
    let duration = impedance_duration_s(len);
    let mut rep = Report::default();
    let mut force = Panel::empty("force F (N)");
    let mut error = Panel::empty("error F_d - F (N)");
    let mut command = Panel::empty("command u (Nm)");
    let mut joint = Panel::empty("joint angle q (deg)");
    for kind in ControllerKind::ALL {
        let mut c = Controller::new(tuning.gains(kind))?;
        let mut mode = Mode::Impedance(ImpedanceParams::default().validate()?);
        let tr = run(&mut c, &mut mode, &setup(PUSH, seed, duration))?;
        let end = tr.t_s.last().copied().unwrap_or(0.0);
        let residual = tr
            .t_s
            .iter()
            .zip(&tr.joint_rad)
            .filter(|(t, _)| **t >= end - RESIDUAL_WINDOW_S)
            .fold(0.0f64, |m, (_, q)| m.max(q.abs() / DEG));
        rep.rows.push(Row::Impedance {
            controller: kind.name(),
            rmse_n: tr.rmse_from(0.0),
            residual_deg: residual,
            cmd_tv_nm_per_s: tr.cmd_tv_nm_per_s_from(0.0),
            at_limit_pct: tr.at_limit_pct_from(0.0),
        });
        // Each controller's F_d follows its own joint angle, so the figure shows each one's error.
        error.series.push(series(
            kind.name().to_uppercase(),
            Hue::Controller(kind),
            &tr,
            |k| tr.ref_n[k] - tr.measured_n[k],
        ));
        add_traces(&mut force, &mut command, &mut joint, kind, &tr);
    }
    rep.figures.push(figure(
        "impedance",
        "Impedance control F_d = -Kq/r, K = 0.035 Nm/deg: push to 20° and release",
        vec![force, error, command, joint],
    ));
    Ok(rep)
}
