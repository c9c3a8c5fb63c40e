//! The status block's smoothness summary (issue 10's `cmd_tv_nm_per_s` and `at_limit_pct`) against the same
//! figures computed independently from the loop's own telemetry samples, on the embedded simulated SEA with
//! `config/sim.toml` (20 N, 0.5 Hz sine, enabled on start).

use sead::rt::channels::Channels;
use sead::rt::cycle::ControlCycle;
use sead::rt::os;
use sead::service::app;
use sead::service::config::Settings;
use sead::service::simulated::sim_params;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;

#[test]
fn status_smoothness_matches_the_telemetry_it_summarizes() {
    let s = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
    let bus = SimBus::new(&sim_params(&s, 1, FaultsConfig::default())).expect("sim");
    let io = app::can_actuators(bus, &s, os::now_ns).expect("actuators");
    let mut c = ControlCycle::new(io, &s).expect("cycle");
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
