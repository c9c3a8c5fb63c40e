//! Service side. The control socket's wire format (docs/control-socket.md): one JSON object per line each way. Parsing and
//! validation are pure; a request that is malformed or beyond the limits becomes an error reply and changes
//! nothing.

use serde::{Deserialize, Serialize};

use crate::control::ModeKind;
use crate::io::actuator::{Axis, MAX_AXES};
use crate::rt::command::{Command, Target};
use crate::rt::histogram::Percentiles;
use crate::rt::lease::{MAX_LEASE_MS, MIN_LEASE_MS};
use crate::service::config::{GainKeys, Limits, SINGLE_AXIS_NAME};

/// What a client may ask, as it arrives on the wire (and as `seactl` writes it). Argument-less requests are
/// empty struct variants so that unknown fields are refused for them too.
#[derive(Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "cmd", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Request {
    Status {},
    Enable {},
    Disable {},
    Reset {},
    Mode {
        #[serde(with = "mode_name")]
        mode: ModeKind,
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
    /// Every raw frame the loop's transports send and receive, from now on, one line each (`FrameLine`).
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
        axes: std::collections::BTreeMap<String, f64>,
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

/// One axis as requests address it: its name and the limits its setpoints are checked against.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisTarget {
    pub name: String,
    pub limits: Limits,
}

/// A validated request and the axis it addresses (axis 0 for requests that address none).
#[derive(Clone, Debug, PartialEq)]
pub struct Addressed {
    pub axis: Axis,
    pub action: Action,
}

/// A mode on the wire is its name (`ModeKind::name`): "tracking", "zero-force", "impedance".
mod mode_name {
    use serde::de::Error;
    use serde::{Deserialize, Deserializer, Serializer};

    use crate::control::ModeKind;

    pub fn serialize<S: Serializer>(mode: &ModeKind, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(mode.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<ModeKind, D::Error> {
        const NAMES: [&str; 3] = ["tracking", "zero-force", "impedance"];
        let name = String::deserialize(d)?;
        ModeKind::from_name(&name).ok_or_else(|| D::Error::unknown_variant(&name, &NAMES))
    }
}

/// A validated request: either for the loop or for the non-real-time side.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    Status,
    Loop(Command),
    /// Gain keys to apply over the running law's parameters (checked against them before the loop sees them).
    Gains(GainKeys),
    Record(String),
    RecordStop,
    Subscribe {
        decimation: u32,
    },
    SubscribeFrames,
    /// Renew this connection's lease (answered by the service side; the loop sees the renewal).
    Renew,
}

/// Largest telemetry decimation a subscriber may ask (one sample per 10 s at 1 kHz).
pub const MAX_DECIMATION: u32 = 10_000;

/// The paper's impedance stiffness (eq 64), used when a mode request does not give one.
pub const DEFAULT_STIFFNESS_NM_PER_DEG: f64 = 0.035;

/// Why a request line was refused.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum RequestError {
    #[error("malformed request: {0}")]
    Malformed(String),
    #[error("{field} = {value}: {problem}")]
    Invalid {
        field: &'static str,
        value: f64,
        problem: &'static str,
    },
    #[error("a gains request needs at least one of wc, wo, alpha0, kp, ki, kd")]
    NoGains,
    #[error(transparent)]
    Gain(crate::service::config::GainError),
    #[error("record path must be an absolute path to a .csv or .mcap file, got {0:?}")]
    RecordPath(String),
    #[error("no axis named {name:?}; the axes are: {known}")]
    UnknownAxis { name: String, known: String },
    #[error("axis must be a string (an axis name), got {0}")]
    AxisNotAName(String),
    #[error("{cmd} addresses one axis: add \"axis\" (one of: {known})")]
    AxisRequired { cmd: &'static str, known: String },
    #[error(
        "{cmd} acts on every axis together (the group is enabled, disabled and reset as a whole): no \"axis\""
    )]
    GroupOnly { cmd: &'static str },
    #[error("setpoints needs at least one axis in \"axes\"")]
    NoSetpoints,
}

/// Parse and validate one request line against the limits of a single axis.
pub fn parse(line: &str, limits: &Limits) -> Result<Action, RequestError> {
    let one = [AxisTarget {
        name: SINGLE_AXIS_NAME.into(),
        limits: *limits,
    }];
    parse_for(line, &one).map(|a| a.action)
}

fn known(axes: &[AxisTarget]) -> String {
    axes.iter()
        .map(|a| a.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Parse one request line and validate it against the axis it addresses: `"axis"` names one of `axes`;
/// without it a per-axis request addresses the only axis, and is refused when there are several.
pub fn parse_for(line: &str, axes: &[AxisTarget]) -> Result<Addressed, RequestError> {
    let malformed = |e: serde_json::Error| RequestError::Malformed(e.to_string());
    let (req, name) = match serde_json::from_str::<Request>(line) {
        Ok(req) => (req, None),
        Err(first) => {
            // Only an `"axis"` key makes a second reading worth it; otherwise the first error stands.
            let mut v: serde_json::Value = serde_json::from_str(line).map_err(malformed)?;
            let Some(axis) = v.as_object_mut().and_then(|o| o.remove("axis")) else {
                return Err(malformed(first));
            };
            let serde_json::Value::String(name) = axis else {
                return Err(RequestError::AxisNotAName(axis.to_string()));
            };
            (serde_json::from_value(v).map_err(malformed)?, Some(name))
        }
    };
    let index = match &name {
        Some(n) => Some(axes.iter().position(|a| &a.name == n).ok_or_else(|| {
            RequestError::UnknownAxis {
                name: n.clone(),
                known: known(axes),
            }
        })?),
        None => None,
    };
    let index = match (req.is_per_axis(), index) {
        (true, Some(i)) => i,
        (true, None) if axes.len() == 1 => 0,
        (true, None) => {
            return Err(RequestError::AxisRequired {
                cmd: req.name(),
                known: known(axes),
            });
        }
        (false, Some(_)) if axes.len() > 1 => {
            return Err(RequestError::GroupOnly { cmd: req.name() });
        }
        (false, _) => 0,
    };
    let (Some(target), Some(axis)) = (axes.get(index), Axis::new(index)) else {
        return Err(RequestError::UnknownAxis {
            name: name.unwrap_or_default(),
            known: known(axes),
        });
    };
    let action = match req {
        Request::Setpoints { axes: forces } => setpoints(&forces, axes)?,
        req => validate(req, &target.limits)?,
    };
    Ok(Addressed { axis, action })
}

fn setpoints(
    forces: &std::collections::BTreeMap<String, f64>,
    axes: &[AxisTarget],
) -> Result<Action, RequestError> {
    if forces.is_empty() {
        return Err(RequestError::NoSetpoints);
    }
    let mut out = [None; MAX_AXES];
    for (name, &f) in forces {
        let i =
            axes.iter()
                .position(|a| &a.name == name)
                .ok_or_else(|| RequestError::UnknownAxis {
                    name: name.clone(),
                    known: known(axes),
                })?;
        out[i] = Some(within("force_n", f, axes[i].limits.setpoint_force_n)?);
    }
    Ok(Action::Loop(Command::Setpoints(out)))
}

fn within(field: &'static str, value: f64, max: f64) -> Result<f64, RequestError> {
    if value.is_finite() && value.abs() <= max {
        Ok(value)
    } else {
        Err(RequestError::Invalid {
            field,
            value,
            problem: "beyond the configured setpoint limit (or not finite)",
        })
    }
}

pub fn validate(req: Request, limits: &Limits) -> Result<Action, RequestError> {
    let max_f = limits.setpoint_force_n;
    Ok(match req {
        Request::Status {} => Action::Status,
        Request::Enable {} => Action::Loop(Command::Enable),
        Request::Disable {} => Action::Loop(Command::Disable),
        Request::Reset {} => Action::Loop(Command::Reset),
        Request::Mode {
            mode,
            stiffness_nm_per_deg,
        } => Action::Loop(match (mode, stiffness_nm_per_deg) {
            (mode @ (ModeKind::Tracking | ModeKind::ZeroForce), None) => Command::Mode {
                mode,
                stiffness_nm_per_rad: 0.0,
            },
            (ModeKind::Impedance, k) => {
                let k = k.unwrap_or(DEFAULT_STIFFNESS_NM_PER_DEG);
                if !(0.0..=1.0).contains(&k) {
                    return Err(RequestError::Invalid {
                        field: "stiffness_nm_per_deg",
                        value: k,
                        problem: "must be between 0 and 1 Nm/deg",
                    });
                }
                Command::Mode {
                    mode: ModeKind::Impedance,
                    stiffness_nm_per_rad: k.to_degrees(),
                }
            }
            (_, Some(k)) => {
                return Err(RequestError::Invalid {
                    field: "stiffness_nm_per_deg",
                    value: k,
                    problem: "only applies to mode impedance",
                });
            }
        }),
        Request::Setpoint { force_n } => Action::Loop(Command::Track(Target::Setpoint(within(
            "force_n", force_n, max_f,
        )?))),
        Request::Sine {
            amplitude_n,
            frequency_hz,
            offset_n,
        } => {
            let amplitude_n = within("amplitude_n", amplitude_n, max_f)?;
            let offset_n = within("offset_n", offset_n, max_f)?;
            within("amplitude_n", amplitude_n.abs() + offset_n.abs(), max_f)?;
            if !(frequency_hz.is_finite() && frequency_hz > 0.0 && frequency_hz <= 100.0) {
                return Err(RequestError::Invalid {
                    field: "frequency_hz",
                    value: frequency_hz,
                    problem: "must be in (0, 100] Hz",
                });
            }
            let peak_rate = 2.0 * std::f64::consts::PI * frequency_hz * amplitude_n.abs();
            if peak_rate > limits.setpoint_rate_n_per_s {
                return Err(RequestError::Invalid {
                    field: "frequency_hz",
                    value: frequency_hz,
                    problem: "the sine's peak rate 2π·f·A exceeds the configured setpoint rate limit",
                });
            }
            Action::Loop(Command::Track(Target::Sine {
                amplitude_n,
                frequency_hz,
                offset_n,
            }))
        }
        Request::Gains(keys) => {
            if keys == GainKeys::default() {
                return Err(RequestError::NoGains);
            }
            limits.gains.check_keys(&keys).map_err(RequestError::Gain)?;
            Action::Gains(keys)
        }
        Request::Record { path } => {
            if !path.starts_with('/')
                || crate::service::record_sink::Format::of(&path).is_none()
                || path.contains('\0')
            {
                return Err(RequestError::RecordPath(path));
            }
            Action::Record(path)
        }
        Request::RecordStop {} => Action::RecordStop,
        Request::SubscribeFrames {} => Action::SubscribeFrames,
        Request::Lease { ms } => {
            if let Some(ms) = ms
                && ms != 0
                && !(MIN_LEASE_MS..=MAX_LEASE_MS).contains(&ms)
            {
                return Err(RequestError::Invalid {
                    field: "ms",
                    value: f64::from(ms),
                    problem: "must be 0 (release) or 10 to 600000 ms",
                });
            }
            Action::Loop(Command::Lease { ms })
        }
        Request::Renew {} => Action::Renew,
        Request::Tare {} => Action::Loop(Command::Tare),
        Request::Setpoints { axes } => {
            let one = [AxisTarget {
                name: SINGLE_AXIS_NAME.into(),
                limits: *limits,
            }];
            setpoints(&axes, &one)?
        }
        Request::Subscribe { decimation } => {
            if !(1..=MAX_DECIMATION).contains(&decimation) {
                return Err(RequestError::Invalid {
                    field: "decimation",
                    value: f64::from(decimation),
                    problem: "must be 1 to 10000",
                });
            }
            Action::Subscribe { decimation }
        }
    })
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
    #[serde(default)]
    pub gains: Option<GainKeys>,
    /// Every axis, in configuration order; the top-level per-axis fields above are axis 0's.
    #[serde(default)]
    pub axes: Vec<AxisView>,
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
    #[serde(default)]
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

/// One telemetry line sent to a subscriber.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TelemetryLine {
    /// The axis' name (`[[axis]] name`).
    #[serde(default)]
    pub axis: String,
    /// The axis' index in the configuration (the MCAP topics' and the CSV's axis, the live view's channel).
    #[serde(default)]
    pub axis_index: usize,
    /// The loop's cycle count: consecutive lines of one axis differ by the decimation; a larger step is
    /// a sample lost on the way (a missed period skips `t_s`, not the cycle).
    #[serde(default)]
    pub cycle: u64,
    pub t_s: f64,
    pub ref_n: f64,
    pub force_n: f64,
    pub cmd_nm: f64,
    pub d_hat: f64,
    pub alpha_hat: f64,
    /// The law's force-rate estimate F̂' (N/s).
    #[serde(default)]
    pub force_rate_hat: f64,
    pub state: String,
    pub fault: Option<String>,
    pub mode: String,
    pub wake_latency_us: f64,
    pub compute_us: f64,
}

/// One reply line.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct Reply {
    pub ok: bool,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub status: Option<Status>,
    /// `gains`: the gains the loop applied and now runs.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub gains: Option<GainKeys>,
}

impl Reply {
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

    pub fn status(s: Status) -> Self {
        Self {
            ok: true,
            error: None,
            status: Some(s),
            gains: None,
        }
    }

    pub fn gains(g: GainKeys) -> Self {
        Self {
            gains: Some(g),
            ..Self::ok()
        }
    }
}

#[cfg(test)]
mod tests;
