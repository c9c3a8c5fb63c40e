//! Service side. The control socket's requests read and validated (docs/control-socket.md): one JSON object per
//! line each way, in the shapes of the `sead-wire` crate; here they become the loop's `rt::command::Command`
//! (or a request for the service side). Parsing and validation are pure; a request that is malformed or
//! beyond the limits becomes an error reply and changes nothing.

use crate::control::ModeKind;
use crate::io::actuator::{Axis, MAX_AXES};
use crate::rt::command::{Command, Target};
use crate::rt::lease::{MAX_LEASE_MS, MIN_LEASE_MS};
use crate::service::config::{GainKeys, Limits, SINGLE_AXIS_NAME};

// The shapes are the wire crate's (one definition for sead, seactl and the bridge); the names stay here
// for the code and tests that use them by this path.
pub use sead_wire::{AxisView, LeaseView, Status};
pub use sead_wire::{MAX_DECIMATION, Request, TelemetryLine};

/// One reply line, with sead's status and gain keys in it.
pub type Reply = sead_wire::Reply;

/// The loop's mode of a wire mode (the names are the same: a test holds them so).
pub fn mode_kind(m: sead_wire::Mode) -> ModeKind {
    match m {
        sead_wire::Mode::Tracking => ModeKind::Tracking,
        sead_wire::Mode::ZeroForce => ModeKind::ZeroForce,
        sead_wire::Mode::Impedance => ModeKind::Impedance,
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
        } => Action::Loop(match (mode_kind(mode), stiffness_nm_per_deg) {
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

#[cfg(test)]
mod tests;
