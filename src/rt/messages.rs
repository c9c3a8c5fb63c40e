//! 1 kHz path. The commands and answers that cross between the loop and the service side: a command in its
//! envelope, what the loop did with it (`Ack`), and why it refused it. Plain values (`Copy`).

use crate::control::gains::GainError;
use crate::control::{ControlConfigError, Gains};
use crate::io::actuator::{ActuatorFault, Axis};
use crate::rt::command::Command;
use crate::rt::lease::{ClientId, LeaseRefusal};
use crate::rt::supervisor::Refusal;

/// A command with the id its acknowledgement will carry.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Envelope {
    pub id: u64,
    /// Who sent it (the lease decides whether it may); `lease::LOCAL` for the daemon itself.
    pub client: ClientId,
    /// The client's process (0 when unknown), for the lease's messages and status.
    pub pid: u32,
    /// `DisableLine::requested` when it was queued: an `Enable` queued before a disable that overtook it
    /// on the disable line is refused, never applied after it.
    pub disable_seq: u64,
    /// The axis a per-axis command (mode, setpoint, gains, tare) addresses; group commands ignore it.
    pub axis: Axis,
    pub command: Command,
}

/// Why the loop did not apply a command.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error(transparent)]
    Refused(#[from] Refusal),
    #[error("refused: {0}")]
    Invalid(#[from] ControlConfigError),
    #[error("the drive is not running: {0}")]
    Drive(ActuatorFault),
    #[error("axis {axis}: the drive is not running: {fault}")]
    DriveOf {
        axis: &'static str,
        fault: ActuatorFault,
    },
    #[error("axis {axis}: {refusal}")]
    RefusedOn {
        axis: &'static str,
        refusal: Refusal,
    },
    #[error("no axis number {0} in this loop")]
    NoSuchAxis(u8),
    #[error("the drive is still starting up")]
    DriveStarting,
    #[error(transparent)]
    Lease(#[from] LeaseRefusal),
    #[error("refused: {0}")]
    Gain(#[from] GainError),
    #[error("refused: a disable was requested after this enable was sent; send enable again")]
    SupersededByDisable,
    #[error("tare refused: {0}")]
    Tare(#[from] TareRefusal),
}

/// Why a force tare was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TareRefusal {
    #[error("the drive must be disabled (and the joint still)")]
    DriveEnabled,
    #[error("a tare is already running")]
    Busy,
    #[error("the drive was enabled during the tare")]
    EnabledDuring,
    #[error("too few sensor frames ({got} of {wanted} within {cycles} cycles)")]
    NoSensor { got: u32, wanted: u32, cycles: u32 },
    #[error("the force reading is moving (standard deviation {std_n:.3} N > {max_n} N)")]
    ForceMoving { std_n: f64, max_n: f64 },
    #[error("the joint is moving ({moved_rad:.4} rad during the tare > {max_rad} rad)")]
    JointMoving { moved_rad: f64, max_rad: f64 },
    #[error(
        "implausible zero: the spring reads {offset_n:.2} N at rest, more than {max_n:.1} N (10 % of limits.force_n) off the configured zero"
    )]
    Implausible { offset_n: f64, max_n: f64 },
}

/// What the loop did with a command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Applied {
    Done,
    /// The gains the loop now runs.
    Gains(Gains),
}

/// Where the loop applied a command: the cycle whose boundary took it from the queue, and its place among
/// the commands that boundary took (a replay applies them again there, in that order).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AppliedAt {
    pub cycle: u64,
    pub order: u8,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ack {
    pub id: u64,
    pub result: Result<Applied, CommandError>,
    /// Where it was applied (a reset or a tare answers later: still the cycle that took it).
    pub at: AppliedAt,
    /// The command as the loop took it.
    pub envelope: Envelope,
}
