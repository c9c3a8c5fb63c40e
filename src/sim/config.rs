//! The TOML file `sea-sim run --config` reads: serde structs closed to unknown keys, turned into
//! `SimParams` (validated by `SimNode::new`). The plant itself runs with its defaults (Table 1).

use serde::Deserialize;

use super::faults::FaultsConfig;
use super::node::{SimParams, Timing};
use crate::plant::HumanMotion;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TimingConfig {
    #[default]
    Lockstep,
    FreeRun,
}

/// What the human does with the joint.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum HumanConfig {
    /// The joint clamped at q = 0 (the paper's bench).
    Fixed,
    Free,
    Hold {
        q_rad: f64,
    },
    MoveBetween {
        q_a_rad: f64,
        q_b_rad: f64,
        dwell_s: f64,
        move_s: f64,
    },
}

impl From<HumanConfig> for HumanMotion {
    fn from(h: HumanConfig) -> Self {
        match h {
            HumanConfig::Fixed => HumanMotion::Fixed,
            HumanConfig::Free => HumanMotion::Free,
            HumanConfig::Hold { q_rad } => HumanMotion::Hold { q_rad },
            HumanConfig::MoveBetween {
                q_a_rad,
                q_b_rad,
                dwell_s,
                move_s,
            } => HumanMotion::MoveBetween {
                q_a_rad,
                q_b_rad,
                dwell_s,
                move_s,
            },
        }
    }
}

/// The whole file; every key optional, defaults as `SimParams::default()`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    pub node_id: Option<u8>,
    pub period_s: Option<f64>,
    pub timing: Option<TimingConfig>,
    pub heartbeat_ms: Option<u16>,
    pub rated_torque_nm: Option<f64>,
    /// The sensor board's CAN id (the daemon's `sensor.frame_id`).
    pub sensor_frame_id: Option<u32>,
    pub seed: Option<u64>,
    pub human: Option<HumanConfig>,
    #[serde(default)]
    pub faults: FaultsConfig,
}

impl SimConfig {
    pub fn parse(text: &str) -> Result<Self, toml::de::Error> {
        toml::from_str(text)
    }

    pub fn params(&self) -> SimParams {
        let d = SimParams::default();
        SimParams {
            node_id: self.node_id.unwrap_or(d.node_id),
            period_s: self.period_s.unwrap_or(d.period_s),
            timing: match self.timing.unwrap_or_default() {
                TimingConfig::Lockstep => Timing::Lockstep,
                TimingConfig::FreeRun => Timing::FreeRun,
            },
            heartbeat_ms: self.heartbeat_ms.unwrap_or(d.heartbeat_ms),
            rated_torque_nm: self.rated_torque_nm.unwrap_or(d.rated_torque_nm),
            sensor_frame_id: self.sensor_frame_id.unwrap_or(d.sensor_frame_id),
            seed: self.seed.unwrap_or(d.seed),
            human: self.human.map_or(d.human, Into::into),
            faults: self.faults,
            ..d
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::SimNode;

    #[test]
    fn example_file_parses_into_valid_params() {
        let c = SimConfig::parse(include_str!("../../tests/data/sea-sim.toml")).unwrap();
        let p = c.params();
        assert_eq!(p.node_id, 1);
        assert_eq!(p.timing, Timing::Lockstep);
        assert!(matches!(p.human, HumanMotion::Fixed));
        assert!(p.faults.drive_fault.is_some());
        assert!(SimNode::new(&p).is_ok());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_rejected() {
        assert!(SimConfig::parse("node = 3").is_err());
        assert!(SimConfig::parse("[faults]\nbogus = 1").is_err());
        assert!(SimConfig::parse("human = { kind = \"hold\", q = 1.0 }").is_err());
        let p = SimConfig::parse("node_id = 0").unwrap().params();
        assert!(SimNode::new(&p).is_err());
        let p = SimConfig::parse("period_s = 0.0").unwrap().params();
        assert!(SimNode::new(&p).is_err());
        // The sensor frame may not sit on a drive COB-ID (TPDO1 of node 1) or beyond 11 bits.
        for id in ["0x181", "0x800", "0x080"] {
            let p = SimConfig::parse(&format!("sensor_frame_id = {id}"))
                .unwrap()
                .params();
            assert!(
                matches!(
                    SimNode::new(&p),
                    Err(crate::sim::SimError::SensorFrameId(_))
                ),
                "{id}"
            );
        }
        let p = SimConfig::parse("sensor_frame_id = 0x130")
            .unwrap()
            .params();
        assert_eq!(p.sensor_frame_id, 0x130);
        assert!(SimNode::new(&p).is_ok());
        let p = SimConfig::parse("timing = \"free-run\"\nhuman = { kind = \"free\" }")
            .unwrap()
            .params();
        assert_eq!((p.timing, p.human), (Timing::FreeRun, HumanMotion::Free));
    }
}
