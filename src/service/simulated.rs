//! Service side (start-up). The embedded simulated SEA (`bus.kind = "sim"`): simulator parameters that agree
//! with the daemon's own configuration (same node, scaling, spring, screw and joint), so the loop sees
//! exactly what hardware with that configuration would send.

use crate::plant::{HumanMotion, SensorParams};
use crate::service::config::{AxisSettings, Settings};
use crate::sim::faults::FaultsConfig;
use crate::sim::{SimParams, Timing};

/// Lockstep simulation of axis 0: the plant advances one period per SYNC the loop sends.
pub fn sim_params(s: &Settings, seed: u64, faults: FaultsConfig) -> SimParams {
    axis_sim_params(s, s.first(), seed, faults)
}

/// One simulated node per `[[axis]]` (its node id, sensor frame, constants), each its own plant and noise
/// (seed + axis index); `faults` go to the axis `faulty` only.
pub fn sim_params_all(
    s: &Settings,
    seed: u64,
    faulty: usize,
    faults: FaultsConfig,
) -> Vec<SimParams> {
    let mut faults = Some(faults);
    s.axes
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let f = if i == faulty {
                faults.take().unwrap_or_default()
            } else {
                FaultsConfig::default()
            };
            axis_sim_params(s, a, seed.wrapping_add(i as u64), f)
        })
        .collect()
}

fn axis_sim_params(s: &Settings, a: &AxisSettings, seed: u64, faults: FaultsConfig) -> SimParams {
    let base = SimParams::default();
    let k_l = a.actuator.spring_stiffness_n_per_m;
    let p = &a.sensor.params;
    let sensors = SensorParams {
        spring_pot_m_per_lsb: p.spring.scale / k_l,
        spring_pot_offset_lsb: -p.spring.offset / p.spring.scale,
        encoder_counts_per_rev: (2.0 * std::f64::consts::PI / p.encoder.scale).round() as u32,
        joint_pot_rad_per_lsb: p.joint.scale,
        joint_pot_offset_lsb: -p.joint.offset / p.joint.scale,
        ..base.sensors
    };
    let mut sea = base.sea;
    sea.spring_stiffness_n_per_m = k_l;
    sea.screw_pitch_m = a.actuator.screw_lead_m;
    sea.joint_radius_m = a.actuator.joint_radius_m;
    SimParams {
        sea,
        sensors,
        human: HumanMotion::Fixed,
        seed,
        node_id: a.drive.node_id,
        period_s: s.cycle.period.as_secs_f64(),
        timing: Timing::Lockstep,
        heartbeat_ms: a.drive.heartbeat_producer_ms,
        rated_torque_nm: a.drive.rated_torque_nm,
        sensor_frame_id: p.can_id,
        faults,
    }
}
