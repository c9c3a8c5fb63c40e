//! The TOML file `sea-sim run --config` reads: serde structs closed to unknown keys, turned into
//! `SimParams` (validated by `SimNode::new`). The plant itself runs with its defaults (Table 1). Its
//! `[[axis]]` tables list several simulated axes at the daemon's `[[axis]]` addresses (`node_id`,
//! `sensor_frame_id`), each its own drive, board and plant, with faults of its own (`[axis.faults]`).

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

/// One simulated axis of `[[axis]]`: the daemon's `[[axis]]` address keys, its seed, its person and faults
/// (the top-level values where not given; seed: the top-level seed + its index).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimAxisConfig {
    /// The daemon's `[[axis]] name` (for messages only).
    pub name: Option<SimName>,
    pub node_id: u8,
    pub sensor_frame_id: u32,
    pub seed: Option<u64>,
    pub human: Option<HumanConfig>,
    #[serde(default)]
    pub faults: FaultsConfig,
}

/// A short axis name, kept `Copy` (at most 32 bytes, as the daemon's).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SimName {
    bytes: [u8; 32],
    len: u8,
}

impl SimName {
    pub fn as_str(&self) -> &str {
        core::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl<'de> Deserialize<'de> for SimName {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        if s.is_empty() || s.len() > 32 {
            return Err(serde::de::Error::custom(format!(
                "axis name {s:?}: 1 to 32 bytes"
            )));
        }
        let mut bytes = [0; 32];
        bytes[..s.len()].copy_from_slice(s.as_bytes());
        Ok(Self {
            bytes,
            len: s.len() as u8,
        })
    }
}

/// Why the axes of a `sea-sim` file were refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SimAxesError {
    #[error("[[axis]] number {axis}: node_id {node_id} is axis number {other}'s too")]
    DuplicateNode {
        axis: usize,
        other: usize,
        node_id: u8,
    },
    #[error("[[axis]] number {axis}: sensor_frame_id 0x{id:03X} is axis number {other}'s too")]
    DuplicateFrame { axis: usize, other: usize, id: u32 },
    #[error("{count} [[axis]] tables: at most {max}")]
    TooMany { count: usize, max: usize },
    #[error("top-level [faults] with [[axis]] tables: put each axis' faults in its [axis.faults]")]
    TopLevelFaults,
}

/// The whole file; every key optional, defaults as `SimParams::default()`.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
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
    /// Several simulated axes (none: one, at `node_id` / `sensor_frame_id`).
    #[serde(default)]
    pub axis: Vec<SimAxisConfig>,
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

    /// One `SimParams` per `[[axis]]`, in order (the top-level keys the defaults), or the one axis of a file
    /// without them; node ids and sensor frames unique.
    pub fn axis_params(&self) -> Result<Vec<SimParams>, SimAxesError> {
        let base = self.params();
        if self.axis.is_empty() {
            return Ok(vec![base]);
        }
        if self.axis.len() > crate::io::actuator::MAX_AXES {
            return Err(SimAxesError::TooMany {
                count: self.axis.len(),
                max: crate::io::actuator::MAX_AXES,
            });
        }
        if self.faults != FaultsConfig::default() {
            return Err(SimAxesError::TopLevelFaults);
        }
        let mut all: Vec<SimParams> = Vec::with_capacity(self.axis.len());
        for (k, a) in self.axis.iter().enumerate() {
            if let Some(other) = all.iter().position(|p| p.node_id == a.node_id) {
                return Err(SimAxesError::DuplicateNode {
                    axis: k + 1,
                    other: other + 1,
                    node_id: a.node_id,
                });
            }
            if let Some(other) = all
                .iter()
                .position(|p| p.sensor_frame_id == a.sensor_frame_id)
            {
                return Err(SimAxesError::DuplicateFrame {
                    axis: k + 1,
                    other: other + 1,
                    id: a.sensor_frame_id,
                });
            }
            all.push(SimParams {
                node_id: a.node_id,
                sensor_frame_id: a.sensor_frame_id,
                seed: a.seed.unwrap_or(base.seed.wrapping_add(k as u64)),
                human: a.human.map_or(base.human, Into::into),
                faults: a.faults,
                ..base
            });
        }
        Ok(all)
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
    fn axis_tables_follow_the_daemons_addresses_each_with_its_own_faults() {
        let text = include_str!("../../config/sea-sim-exo-vcan.toml");
        let p = SimConfig::parse(text).unwrap().axis_params().unwrap();
        let daemon =
            crate::service::config::Settings::parse(include_str!("../../config/exo-vcan.toml"))
                .unwrap();
        assert_eq!(p.len(), daemon.axes.len());
        for (sim, axis) in p.iter().zip(&daemon.axes) {
            assert_eq!(sim.node_id, axis.drive.node_id, "{}", axis.name);
            assert_eq!(
                sim.sensor_frame_id, axis.sensor.params.can_id,
                "{}",
                axis.name
            );
            assert!(SimNode::new(sim).is_ok());
        }
        assert_eq!((p[0].seed, p[1].seed), (1, 2));
        let two = SimConfig::parse(
            "seed = 5\n[[axis]]\nnode_id = 3\nsensor_frame_id = 0x130\n[[axis]]\nnode_id = 4\nsensor_frame_id = 0x131\nseed = 9\n[axis.faults]\ndrop_sensor = { from_s = 1.0, to_s = 2.0 }\n",
        )
        .unwrap()
        .axis_params()
        .unwrap();
        assert_eq!((two[0].node_id, two[1].node_id), (3, 4));
        assert_eq!((two[0].seed, two[1].seed), (5, 9));
        assert!(two[0].faults.drop_sensor.is_none() && two[1].faults.drop_sensor.is_some());
        // A file without [[axis]] is the one axis it always was.
        let one = SimConfig::parse("node_id = 7")
            .unwrap()
            .axis_params()
            .unwrap();
        assert_eq!((one.len(), one[0].node_id), (1, 7));
    }

    #[test]
    fn axis_tables_that_collide_or_leave_faults_unplaced_are_refused() {
        let dup = "[[axis]]\nnode_id = 1\nsensor_frame_id = 0x120\n[[axis]]\nnode_id = 1\nsensor_frame_id = 0x121\n";
        assert_eq!(
            SimConfig::parse(dup).unwrap().axis_params(),
            Err(SimAxesError::DuplicateNode {
                axis: 2,
                other: 1,
                node_id: 1
            })
        );
        let dup = "[[axis]]\nnode_id = 1\nsensor_frame_id = 0x120\n[[axis]]\nnode_id = 2\nsensor_frame_id = 0x120\n";
        assert!(matches!(
            SimConfig::parse(dup).unwrap().axis_params(),
            Err(SimAxesError::DuplicateFrame { axis: 2, .. })
        ));
        let faults = "[faults]\ndrive_fault = { at_s = 1.0 }\n[[axis]]\nnode_id = 1\nsensor_frame_id = 0x120\n";
        assert_eq!(
            SimConfig::parse(faults).unwrap().axis_params(),
            Err(SimAxesError::TopLevelFaults)
        );
        assert!(
            SimConfig::parse("[[axis]]\nnode_id = 1\n").is_err(),
            "its frame id is required"
        );
        assert!(
            SimConfig::parse("[[axis]]\nnode_id = 1\nsensor_frame_id = 0x120\nbogus = 1\n")
                .is_err()
        );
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
