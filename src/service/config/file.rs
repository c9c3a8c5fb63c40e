//! Service side. The TOML file as written by people: serde structs, every table closed to unknown keys.
//! Nothing here is trusted; `validate` turns it into `Settings`.

use serde::Deserialize;

use crate::control::gains::GainKeys;
use crate::sim::faults::FaultsConfig;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct File {
    /// `[bus]` (one bus) or `[[bus]]` tables (several CAN buses, each named).
    pub bus: Buses,
    pub drive: Drive,
    pub sensor: Sensor,
    pub actuator: Actuator,
    pub limits: Limits,
    pub controller: Controller,
    pub reference: Reference,
    #[serde(rename = "loop")]
    pub cycle: Loop,
    pub socket: Socket,
    #[serde(default)]
    pub telemetry: Telemetry,
    pub ethercat: Option<Ethercat>,
    pub group: Option<Group>,
    /// `[simulator]`: the embedded simulator's fault schedule (`bus.kind = "sim"` only).
    pub simulator: Option<Simulator>,
    /// `[[axis]]` tables, each merged over the top-level tables before it is read as a whole `File`.
    #[serde(default)]
    pub axis: Vec<toml::Table>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Group {
    pub fault_policy: Option<String>,
    pub on_peer_fault: Option<String>,
    pub hold_stiffness_nm_per_rad: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bus {
    /// What `[[axis]] bus` names (required with several `[[bus]]` tables).
    pub name: Option<String>,
    pub kind: String,
    pub iface: Option<String>,
    pub seed: Option<u64>,
    pub bitrate: Option<i64>,
    /// This bus's collect deadline (default `loop.collect_deadline_us`).
    pub collect_deadline_us: Option<i64>,
}

/// The single `[bus]` table, or an array of `[[bus]]` tables.
#[derive(Debug)]
pub enum Buses {
    One(Bus),
    Many(Vec<Bus>),
}

impl Buses {
    pub fn all(&self) -> &[Bus] {
        match self {
            Self::One(b) => std::slice::from_ref(b),
            Self::Many(v) => v,
        }
    }
}

impl<'de> Deserialize<'de> for Buses {
    // By hand: an untagged enum would hide the key that is wrong behind "did not match any variant".
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        match toml::Value::deserialize(d)? {
            v @ toml::Value::Table(_) => v.try_into().map(Self::One).map_err(D::Error::custom),
            v @ toml::Value::Array(_) => v.try_into().map(Self::Many).map_err(D::Error::custom),
            other => Err(D::Error::custom(format!(
                "bus must be a [bus] table or [[bus]] tables, not {}",
                other.type_str()
            ))),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Drive {
    pub node_id: i64,
    pub rated_torque_nm: f64,
    pub heartbeat_producer_ms: i64,
    pub heartbeat_timeout_ms: f64,
    pub sdo_timeout_ms: Option<f64>,
    pub state_timeout_ms: Option<f64>,
    pub master_node_id: Option<i64>,
    pub master_heartbeat_ms: Option<i64>,
    pub master_timeout_ms: Option<i64>,
    pub on_master_loss: Option<String>,
    pub quick_stop_ramp_ms: Option<i64>,
    pub tpdo_missing_cycles: Option<i64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensor {
    pub frame_id: i64,
    pub dbc: Option<String>,
    pub encoder_counts_per_rev: i64,
    pub spring_m_per_lsb: f64,
    pub spring_zero_lsb: f64,
    pub joint_rad_per_lsb: f64,
    pub joint_zero_lsb: f64,
    pub adc_min: i64,
    pub adc_max: i64,
    pub stale_cycles: i64,
    pub stuck_cycles: i64,
    pub lost_max: Option<i64>,
    pub lost_window_cycles: Option<i64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actuator {
    pub spring_stiffness_n_per_m: f64,
    pub screw_lead_m: f64,
    pub joint_radius_m: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    pub force_n: f64,
    pub deflection_m: f64,
    pub torque_nm: f64,
    pub setpoint_force_n: f64,
    pub setpoint_rate_n_per_s: f64,
    pub wc_max: Option<f64>,
    pub wo_max: Option<f64>,
    pub alpha0_min: Option<f64>,
    pub alpha0_max: Option<f64>,
    pub kp_max: Option<f64>,
    pub ki_max: Option<f64>,
    pub kd_max: Option<f64>,
    pub joint_min_rad: Option<f64>,
    pub joint_max_rad: Option<f64>,
    pub joint_margin_rad: Option<f64>,
    pub joint_wall_nm_per_rad: Option<f64>,
    pub joint_speed_rad_s: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Controller {
    pub kind: String,
    pub wc: Option<f64>,
    pub wo: Option<f64>,
    pub alpha0: Option<f64>,
    pub kp: Option<f64>,
    pub ki: Option<f64>,
    pub kd: Option<f64>,
}

impl Controller {
    pub fn keys(&self) -> GainKeys {
        GainKeys {
            wc: self.wc,
            wo: self.wo,
            alpha0: self.alpha0,
            kp: self.kp,
            ki: self.ki,
            kd: self.kd,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    pub kind: String,
    #[serde(default)]
    pub force_n: f64,
    #[serde(default)]
    pub amplitude_n: f64,
    #[serde(default)]
    pub frequency_hz: f64,
    #[serde(default)]
    pub offset_n: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Loop {
    pub period_us: i64,
    pub collect_deadline_us: i64,
    pub priority: i64,
    pub cpu: Option<i64>,
    pub overrun: String,
    pub overrun_fault_after: i64,
    pub enable_on_start: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Socket {
    pub path: String,
    pub group: Option<String>,
    pub max_clients: Option<i64>,
    pub lease_ms: Option<i64>,
    pub on_lease_expired: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Telemetry {
    pub queue_len: i64,
    pub status_line: bool,
}

impl Default for Telemetry {
    fn default() -> Self {
        Self {
            queue_len: 4096,
            status_line: true,
        }
    }
}

/// `[ethercat]` (`bus.kind = "ethercat"`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ethercat {
    pub iface: String,
    pub position: Option<i64>,
    pub alias: Option<i64>,
    pub sm_watchdog_ms: Option<f64>,
    pub pdu_timeout_us: Option<i64>,
    pub lost_cycles: Option<i64>,
    pub abort_connection_option: Option<i64>,
    pub quick_stop_option: Option<i64>,
    pub fault_reaction_option: Option<i64>,
    pub state_timeout_ms: Option<f64>,
    pub dc_sync0: Option<bool>,
}

/// `[simulator]` (`bus.kind = "sim"` only).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Simulator {
    pub faults_axis: Option<String>,
    #[serde(default)]
    pub faults: FaultsConfig,
}

/// An `[[axis]]`'s own SubDevice keys.
pub const ETHERCAT_AXIS_KEYS: [&str; 2] = ["ethercat_position", "ethercat_alias"];
