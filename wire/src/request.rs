//! The control socket's requests, as they arrive on the wire and as clients write them.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Largest telemetry decimation a subscriber may ask (one sample per 10 s at 1 kHz).
pub const MAX_DECIMATION: u32 = 10_000;

/// A mode's wire names, in [`Mode::ALL`] order.
pub const MODES: [&str; 3] = ["tracking", "zero-force", "impedance"];

/// A mode on the wire. A mirror of sead's `control::ModeKind` (which carries the loop's behaviour and
/// stays in sead); sead converts, and a test there holds the names equal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    Tracking,
    ZeroForce,
    Impedance,
}

impl Mode {
    pub const ALL: [Mode; 3] = [Mode::Tracking, Mode::ZeroForce, Mode::Impedance];

    pub fn name(self) -> &'static str {
        MODES[self as usize]
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }
}

/// The gain keys a person may set; which apply depends on the law. The body of a `gains` request and what
/// a reply and `status` say a law runs; also what the loop applies (sead's `control::gains`). Plain data.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GainKeys {
    /// Controller bandwidth ωc (rad/s), MFFC laws.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wc: Option<f64>,
    /// Observer bandwidth ωo (rad/s), MFFC laws.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wo: Option<f64>,
    /// Input gain α0 (EESO: initial value; LESO: the fixed α), N/s² per Nm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha0: Option<f64>,
    /// PID-FC and DOBC gains (Nm/N, Nm/(N s), Nm s/N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kp: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ki: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd: Option<f64>,
}

impl GainKeys {
    /// Every key with its name, in the order wc, wo, alpha0, kp, ki, kd; `None` for a key not given.
    pub fn entries(&self) -> [(&'static str, Option<f64>); 6] {
        [
            ("wc", self.wc),
            ("wo", self.wo),
            ("alpha0", self.alpha0),
            ("kp", self.kp),
            ("ki", self.ki),
            ("kd", self.kd),
        ]
    }
}

/// What a client may ask. Argument-less requests are empty struct variants so that unknown fields are
/// refused for them too. A request to one of several axes also carries `"axis"` (write it with
/// [`ForAxis`]); sead reads it before the rest.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "cmd", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Request {
    Status {},
    Enable {},
    Disable {},
    Reset {},
    Mode {
        mode: Mode,
        /// Impedance mode only: joint stiffness K (Nm/deg) of F_d = −K·q/r (eq 64).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        stiffness_nm_per_deg: Option<f64>,
    },
    Setpoint {
        force_n: f64,
    },
    Sine {
        amplitude_n: f64,
        frequency_hz: f64,
        #[serde(default)]
        offset_n: f64,
    },
    /// Only the keys given change; which keys apply depends on the running law.
    Gains(GainKeys),
    Record {
        path: String,
    },
    RecordStop {},
    Subscribe {
        decimation: u32,
    },
    /// Every raw frame the loop's transports send and receive, from now on, one line each.
    SubscribeFrames {},
    /// Take (or extend) the command lease for `ms` (the configured `[socket] lease_ms` when absent); `ms = 0`
    /// releases it (and leaves an expired lease's fallback).
    Lease {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ms: Option<u32>,
    },
    /// Renew the lease this connection holds (any request does; this one does nothing else).
    Renew {},
    /// Take the spring force zero from a short average (drive disabled, joint still).
    Tare {},
    /// Every named axis' streamed setpoint (N), applied at the same cycle boundary.
    Setpoints {
        axes: BTreeMap<String, f64>,
    },
}

impl Request {
    /// The request's `cmd`.
    pub fn name(&self) -> &'static str {
        match self {
            Request::Status {} => "status",
            Request::Enable {} => "enable",
            Request::Disable {} => "disable",
            Request::Reset {} => "reset",
            Request::Mode { .. } => "mode",
            Request::Setpoint { .. } => "setpoint",
            Request::Sine { .. } => "sine",
            Request::Gains(_) => "gains",
            Request::Record { .. } => "record",
            Request::RecordStop {} => "record-stop",
            Request::Subscribe { .. } => "subscribe",
            Request::SubscribeFrames {} => "subscribe-frames",
            Request::Lease { .. } => "lease",
            Request::Renew {} => "renew",
            Request::Tare {} => "tare",
            Request::Setpoints { .. } => "setpoints",
        }
    }

    /// Requests that address one axis (`"axis"`); the others act on the group (or on none).
    pub fn is_per_axis(&self) -> bool {
        matches!(
            self,
            Request::Mode { .. }
                | Request::Setpoint { .. }
                | Request::Sine { .. }
                | Request::Gains(_)
                | Request::Tare {}
        )
    }
}

/// A request as a client writes it: its fields, then `"axis"` when given
/// (`{"cmd":"setpoint","force_n":12.5,"axis":"knee_l"}`).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ForAxis<'a> {
    #[serde(flatten)]
    pub request: &'a Request,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub axis: Option<&'a str>,
}
