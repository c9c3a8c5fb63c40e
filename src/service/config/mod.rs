//! Service side. Configuration: the TOML file (`file`, serde tables closed to unknown keys) validated by
//! `check` into the typed `settings` before anything starts, and turned into the loop's own parameters
//! (`loop_params`: `rt::params`). A bad file yields one `ConfigError` naming the key, the value, what is
//! wrong and, where known, the line.

mod axes;
pub mod budget;
mod buses;
mod check;
mod ethercat;
mod file;
mod locate;
mod loop_params;
mod settings;
mod simulator;

pub use crate::control::gains::{
    BANDWIDTH_NYQUIST_CAP, BANDWIDTH_NYQUIST_FRACTION, GainError, GainKeys, GainRanges,
    apply as apply_gains, keys_of,
};
pub use crate::rt::params::{
    ActuatorSettings, DEFAULT_JOINT_MARGIN_RAD, DEFAULT_JOINT_WALL_NM_PER_RAD, FaultPolicy,
    GroupSettings, JointRange, Limits, LoopSettings, OverrunPolicy, PeerFaultReaction,
    ReferenceSettings, SensorChecks,
};
pub use ethercat::{EthercatSettings, SubDeviceAddress};
pub use settings::*;
pub use simulator::SimulatorSettings;

use std::path::PathBuf;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}{message}", line_prefix(*line))]
    Syntax {
        line: Option<usize>,
        message: String,
    },
    #[error("{}{key} = {value}: {problem}", line_prefix(*line))]
    Invalid {
        key: &'static str,
        value: String,
        problem: String,
        line: Option<usize>,
    },
    /// A problem of one `[[axis]]` (its own key or a top-level default it inherits).
    #[error("axis {axis}: {source}")]
    Axis {
        axis: String,
        source: Box<ConfigError>,
    },
}

impl ConfigError {
    /// `e`, said of the `[[axis]]` called `axis`.
    pub(super) fn for_axis(axis: &str, e: ConfigError) -> ConfigError {
        ConfigError::Axis {
            axis: axis.to_string(),
            source: Box::new(e),
        }
    }
}

fn line_prefix(line: Option<usize>) -> String {
    line.map(|l| format!("line {l}: ")).unwrap_or_default()
}

#[cfg(test)]
mod tests;
