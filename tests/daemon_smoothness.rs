//! The status block's smoothness summary (issue 10's `cmd_tv_nm_per_s` and `at_limit_pct`) against the same
//! figures computed independently from the loop's own telemetry samples, on the embedded simulated SEA with
//! `config/sim.toml` (20 N, 0.5 Hz sine, enabled on start).

use sead::os;
use sead::rt::channels::Channels;
use sead::rt::cycle::ControlCycle;
use sead::service::app;
use sead::service::config::Settings;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;
use sead_test_support::inproc::sim_cycle;

#[test]
fn status_smoothness_matches_the_telemetry_it_summarizes() {
    let s = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
    let mut c = sim_cycle(&s, FaultsConfig::default());
    let ch = Channels::new(16);
    let limit = s.first().limits.torque_nm;

    let (mut variation, mut enabled_s, mut enabled, mut at_limit) = (0.0_f64, 0.0, 0u64, 0u64);
    let mut last: Option<(f64, f64)> = None;
    for k in 0..8_000u64 {
        let sample = c.step(k * 1_000_000, false, &ch);
        ch.status.publish(&sample);
        if sample.state.name() != "enabled" {
            last = None;
            continue;
        }
        if let Some((t, u)) = last {
            variation += (sample.cmd_nm - u).abs();
            enabled_s += sample.t_s - t;
        } else {
            (variation, enabled_s, enabled, at_limit) = (0.0, 0.0, 0, 0);
        }
        enabled += 1;
        at_limit += u64::from(sample.cmd_nm.abs() >= limit);
        last = Some((sample.t_s, sample.cmd_nm));
    }
    assert!(
        enabled > 5_000,
        "the loop enables on start: {enabled} enabled cycles"
    );
    let m = ch.status.snapshot().smoothness;
    let tv = variation / enabled_s;
    assert!(
        (m.cmd_tv_nm_per_s - tv).abs() <= 1e-9 * tv.max(1.0),
        "status {} Nm/s, telemetry {tv} Nm/s",
        m.cmd_tv_nm_per_s
    );
    let pct = 100.0 * at_limit as f64 / enabled as f64;
    assert!(
        (m.at_limit_pct - pct).abs() < 1e-9,
        "status {} %, telemetry {pct} %",
        m.at_limit_pct
    );
    // A force loop that moves its command at all, and the figures issue 10 measured for this run.
    assert!(tv > 0.1 && tv < 10.0, "{tv} Nm/s");
    println!(
        "config/sim.toml, {enabled} enabled cycles: command TV {tv:.3} Nm/s, at the limit {pct:.2} %"
    );
}

/// Every axis' own smoothness in the status block (`status`'s `axes` array): six axes of
/// `config/exo-sim.toml` (each its own plant and sensor noise), each axis' figures against its own telemetry.
#[test]
fn every_axis_has_its_own_smoothness_in_status() {
    use sead::io::actuator::Axis;
    use sead::service::simulated::sim_params_all;
    let s = Settings::parse(include_str!("../config/exo-sim.toml")).expect("exo-sim.toml");
    // Axis 3 (knee_r) tracks a larger sine than the others: its command moves more.
    let text = include_str!("../config/exo-sim.toml").replacen(
        "name = \"knee_r\"\nnode_id = 4\nsensor_frame_id = 0x123\n",
        "name = \"knee_r\"\nnode_id = 4\nsensor_frame_id = 0x123\n[axis.reference]\namplitude_n = 60.0\n",
        1,
    );
    let s2 = Settings::parse(&text).expect("exo-sim with a larger knee_r sine");
    assert_eq!(s.axes.len(), s2.axes.len());
    let bus = SimBus::with_nodes(&sim_params_all(&s2, 1, 0, FaultsConfig::default())).expect("sim");
    let io = app::can_actuators(bus, &s2, os::now_ns).expect("actuators");
    let mut c = ControlCycle::new(io, &s2).expect("cycle");
    let ch = Channels::new(16);
    let n = s2.axes.len();
    let mut variation = vec![0.0_f64; n];
    let mut enabled_s = vec![0.0_f64; n];
    let mut last: Vec<Option<(f64, f64)>> = vec![None; n];
    for k in 0..4_000u64 {
        c.step(k * 1_000_000, false, &ch);
        for sample in c.samples() {
            ch.status.publish(sample);
            let i = sample.axis.index();
            if sample.state.name() != "enabled" {
                last[i] = None;
                continue;
            }
            if let Some((t, u)) = last[i] {
                variation[i] += (sample.cmd_nm - u).abs();
                enabled_s[i] += sample.t_s - t;
            } else {
                (variation[i], enabled_s[i]) = (0.0, 0.0);
            }
            last[i] = Some((sample.t_s, sample.cmd_nm));
        }
    }
    let tvs: Vec<f64> = (0..n)
        .map(|i| {
            let m = ch
                .status
                .axis_snapshot(Axis::new(i).expect("axis"))
                .smoothness;
            let tv = variation[i] / enabled_s[i];
            assert!(
                (m.cmd_tv_nm_per_s - tv).abs() <= 1e-9 * tv.max(1.0),
                "{}: status {} Nm/s, telemetry {tv} Nm/s",
                s2.axes[i].name,
                m.cmd_tv_nm_per_s
            );
            println!(
                "{}: command TV {tv:.3} Nm/s, at the limit {:.2} %",
                s2.axes[i].name, m.at_limit_pct
            );
            tv
        })
        .collect();
    assert_eq!(
        ch.status.snapshot().smoothness,
        ch.status.axis_snapshot(Axis::FIRST).smoothness,
        "the top level is axis 0's"
    );
    assert!(
        tvs.iter().enumerate().all(|(i, &tv)| i == 3 || tvs[3] > tv),
        "the larger sine's command moves more than any other axis': {tvs:?}"
    );
}
