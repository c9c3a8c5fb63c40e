//! 1 kHz path. The loop's own instructions: what the service side may ask of the cycle, validated before
//! they cross the command queue (`Copy`, fixed size) and applied at the next cycle boundary. The control
//! socket's wire format (`service::protocol`) converts into these; the loop never sees the wire.

use crate::control::gains::GainKeys;
use crate::control::{Gains, ModeKind};
use crate::io::actuator::MAX_AXES;

/// The force reference the loop should follow.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Target {
    /// A streamed constant setpoint (N), smoothed by the prefilter.
    Setpoint(f64),
    Sine {
        amplitude_n: f64,
        frequency_hz: f64,
        offset_n: f64,
    },
}

/// A validated instruction for the loop.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Command {
    Enable,
    Disable,
    Reset,
    /// Switch the kind of reference; tracking resumes the kept target.
    Mode {
        mode: ModeKind,
        /// Joint stiffness K in Nm/rad; read by the impedance mode only.
        stiffness_nm_per_rad: f64,
    },
    Track(Target),
    /// One streamed setpoint (N) per axis, `None` leaves that axis alone; all applied at the same cycle
    /// boundary (a gait generator's joints move together).
    Setpoints([Option<f64>; MAX_AXES]),
    /// A complete, validated parameter set (same law: retune; another law: bumpless switch); SIGHUP.
    Gains(Gains),
    /// Gain keys applied by the loop over the gains it runs (the one writer); the ack carries the result.
    Retune(GainKeys),
    /// Take, extend or (`ms = Some(0)`) release the command lease (`None`: the configured default).
    Lease {
        ms: Option<u32>,
    },
    /// Take the spring force zero from a short average (drive disabled, joint still).
    Tare,
}

impl Command {
    /// Commands the lease holder owns: setpoints, mode, gains and the force zero.
    pub fn is_owned(&self) -> bool {
        matches!(
            self,
            Command::Mode { .. }
                | Command::Track(_)
                | Command::Setpoints(_)
                | Command::Gains(_)
                | Command::Retune(_)
                | Command::Tare
        )
    }
}
