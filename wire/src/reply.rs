//! The control socket's replies and the `status` object.
//!
//! The gain keys and latency percentiles are this crate's plain types, which sead's loop and histograms
//! use too (one representation). `Reply`'s status is a type parameter, so that the bridge can forward the
//! object as sead wrote it.

use serde::{Deserialize, Serialize};

use crate::request::GainKeys;

/// Latency percentiles in microseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

/// Everything `status` reports.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Status {
    pub state: String,
    pub fault: Option<String>,
    pub mode: String,
    /// Loop time (s since the loop started): cycles / time_s is the achieved rate.
    pub time_s: f64,
    pub cycles: u64,
    pub overruns: u64,
    pub missed_periods: u64,
    pub telemetry_dropped: u64,
    pub force_n: f64,
    pub reference_n: f64,
    pub command_nm: f64,
    pub wake_latency_us: Percentiles,
    pub compute_us: Percentiles,
    pub frame_to_command_us: Percentiles,
    /// Total variation of the command per second of enabled time since the latest enable (Nm/s).
    pub cmd_tv_nm_per_s: f64,
    /// Share of enabled cycles since the latest enable whose command sat at the torque limit (%).
    pub at_limit_pct: f64,
    /// The drive's power stage is supplied (CiA 402 "voltage enabled"); false under STO.
    pub drive_voltage_enabled: bool,
    pub recording: Option<String>,
    pub realtime: bool,
    /// The command lease.
    #[serde(default)]
    pub lease: LeaseView,
    /// Clients served now, of `max_clients`.
    #[serde(default)]
    pub clients: usize,
    #[serde(default)]
    pub max_clients: usize,
    /// The spring force zero in use: the tare's offset from the configured zero (N) ...
    #[serde(default)]
    pub force_zero_n: f64,
    /// ... and the spring potentiometer reading that means 0 N (LSB).
    #[serde(default)]
    pub spring_zero_lsb: f64,
    /// The law axis 0 runs ("eeso-mffc", "leso-mffc", "pid-fc", "dobc") ...
    #[serde(default)]
    pub law: Option<String>,
    /// ... and its gains (the keys `gains` takes for that law); both `null` before the loop's first cycle.
    #[serde(default = "none")]
    pub gains: Option<GainKeys>,
    /// Every axis, in configuration order; the top-level per-axis fields above are axis 0's.
    #[serde(default = "Vec::new")]
    pub axes: Vec<AxisView>,
}

// `#[serde(default)]` on a generic field would ask `G: Default` of every deserialisation.
fn none<T>() -> Option<T> {
    None
}

/// One axis in `status`: the per-axis fields of the top level, for that axis.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct AxisView {
    pub name: String,
    pub state: String,
    pub fault: Option<String>,
    pub mode: String,
    pub force_n: f64,
    pub reference_n: f64,
    pub command_nm: f64,
    pub drive_voltage_enabled: bool,
    pub force_zero_n: f64,
    pub spring_zero_lsb: f64,
    /// This axis' command total variation per second of enabled time since the latest enable (Nm/s) ...
    #[serde(default)]
    pub cmd_tv_nm_per_s: f64,
    /// ... and its share of enabled cycles at the torque limit (%).
    #[serde(default)]
    pub at_limit_pct: f64,
    /// The law it runs now and its gains, as the loop published them (the keys `gains` takes for that law).
    #[serde(default)]
    pub law: Option<String>,
    #[serde(default = "none")]
    pub gains: Option<GainKeys>,
}

/// The command lease in `status`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct LeaseView {
    /// "none" (anyone may command), "held", or "expired" (the axis is in its fallback until a client takes
    /// a new lease or releases it).
    pub state: String,
    /// Client number and process of the holder (or of the holder whose lease expired).
    pub holder: Option<u64>,
    pub holder_pid: Option<u32>,
    /// Held: loop time left before it expires unless renewed.
    pub expires_in_ms: Option<f64>,
    pub expired: bool,
    /// Expired: "timeout" or "disconnected".
    pub reason: Option<String>,
    /// What an expiry does: "zero-force" or "disable" (`[socket] on_lease_expired`).
    pub fallback: String,
}

/// One reply line: `{"ok":true}`, `{"ok":false,"error":...}`, with `status` or with `gains`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Reply<S = Status> {
    pub ok: bool,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none", default = "none")]
    pub status: Option<S>,
    /// `gains`: the gains the loop applied and now runs.
    #[serde(skip_serializing_if = "Option::is_none", default = "none")]
    pub gains: Option<GainKeys>,
}

impl<S> Reply<S> {
    pub fn ok() -> Self {
        Self {
            ok: true,
            error: None,
            status: None,
            gains: None,
        }
    }

    pub fn error(e: impl ToString) -> Self {
        Self {
            ok: false,
            error: Some(e.to_string()),
            status: None,
            gains: None,
        }
    }

    pub fn status(s: S) -> Self {
        Self {
            status: Some(s),
            ..Self::ok()
        }
    }

    pub fn gains(g: GainKeys) -> Self {
        Self {
            gains: Some(g),
            ..Self::ok()
        }
    }
}
