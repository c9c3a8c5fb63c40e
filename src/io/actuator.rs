//! 1 kHz path. The seam between the loop and the actuators' transports: [`ActuatorIo`], axis-indexed with a
//! fixed capacity, and the transport-neutral types that cross it (feedback in, a power request and a torque
//! out, link and drive faults). CANopen over CAN is one implementation (`io::can_actuators`); the
//! supervisor, the controllers, the telemetry and the socket see only what is here.
//!
//! Architecture invariant: nothing here names a transport (no frame, no COB-ID, no SDO); an implementation
//! allocates nothing and takes no lock in its cycle methods.

use std::sync::Arc;

use crate::io::cia402::Cia402State;
use crate::io::frame_tap::FrameTap;
use crate::io::sensor::SensorMeasurement;

/// Most axes one `ActuatorIo` serves (and one loop controls): an exoskeleton has 2 to 6.
pub const MAX_AXES: usize = 8;

/// An axis index below [`MAX_AXES`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Axis(u8);

impl Axis {
    pub const FIRST: Axis = Axis(0);

    /// `None` beyond the capacity.
    pub const fn new(index: usize) -> Option<Self> {
        if index < MAX_AXES {
            Some(Self(index as u8))
        } else {
            None
        }
    }

    pub const fn index(self) -> usize {
        self.0 as usize
    }
}

/// Where the drive's bring-up is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum DrivePhase {
    /// Configuring the drive; no torque yet.
    Starting,
    /// Configured and exchanging cyclic data.
    Running,
    /// Start-up failed; a fault reset starts it over.
    Failed,
}

/// Why the transport stopped trusting a drive, whatever the transport. The first cause is latched by the
/// implementation until a fault reset.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, thiserror::Error, serde::Serialize, serde::Deserialize,
)]
pub enum ActuatorFault {
    /// The link to the drive went silent (CANopen: heartbeat lost).
    #[error("drive link lost")]
    LinkLost,
    /// The transport itself failed (CAN: bus-off).
    #[error("link error")]
    LinkError,
    /// The drive reports a fault: its error code (CANopen: the EMCY code) or, where it gives none, its
    /// statusword.
    #[error("drive reports a fault (code {code:#06x})")]
    Drive { code: u16 },
    /// The drive left its operational communication state on its own (CANopen: NMT).
    #[error("drive left operation")]
    LeftOperation,
    /// The CiA 402 enable sequence did not advance in time.
    #[error("enable sequence stuck in {0:?}")]
    EnableTimeout(Cia402State),
    /// Start-up (configuration, identity or parameter check) failed.
    #[error("drive start-up failed")]
    StartUp,
    /// The drive rebooted (power, reset) and lost its configuration (CANopen: a boot-up message).
    #[error("drive rebooted")]
    Rebooted,
    /// The drive left operation enabled on its own while asked to be there: its quick-stop input, STO
    /// (`voltage_enabled` false), a panel. `quick_stop`: it is in quick stop active.
    #[error("drive left operation enabled by itself")]
    LeftEnabled {
        voltage_enabled: bool,
        quick_stop: bool,
    },
    /// A status word that is no defined CiA 402 state.
    #[error("undefined drive status {0:#06x}")]
    UndefinedStatus(u16),
    /// The drive's cyclic feedback stopped coming (CANopen: TPDO1) while its link stayed up.
    #[error("drive feedback missing")]
    FeedbackMissing,
}

/// The drive's identity as it reports it (CiA 301 0x1018 on CANopen; the same object on EtherCAT CoE).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DriveIdentity {
    pub vendor_id: u32,
    pub product_code: u32,
}

impl std::fmt::Display for DriveIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "vendor {:#010x}, product {:#010x}",
            self.vendor_id, self.product_code
        )
    }
}

/// The drive as the loop sees it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DriveStatus {
    pub phase: DrivePhase,
    pub state: Option<Cia402State>,
    /// In operation enabled, asked to be, and nothing latched: torque commands pass.
    pub torque_enabled: bool,
    pub fault: Option<ActuatorFault>,
    pub torque_actual_nm: f64,
    /// Motor position (encoder counts).
    pub position_counts: i32,
    /// The drive reports its power stage supplied (CiA 402 statusword bit 4); false under STO.
    pub voltage_enabled: bool,
    /// Read at start-up; `None` before.
    pub identity: Option<DriveIdentity>,
}

/// What one axis delivered this cycle.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Feedback {
    /// The sensor sample that arrived this cycle, if a valid one did.
    pub sensor: Option<SensorMeasurement>,
    /// A sensor sample came but its readings were outside the plausible range.
    pub sensor_implausible: bool,
    /// Samples lost (by the board's counter) between the previous accepted one and this cycle's.
    pub sensor_lost: u16,
    /// The sensor board restarted (its counter began again at zero): its encoder zero is gone.
    pub sensor_restarted: bool,
    /// Sensor frames that came this cycle but belonged to an earlier trigger (dropped).
    pub sensor_late: u16,
    pub drive: DriveStatus,
}

impl Feedback {
    /// An axis with nothing connected: no sensor, the drive failed with its link lost.
    pub const DISCONNECTED: Feedback = Feedback {
        sensor: None,
        sensor_implausible: false,
        sensor_lost: 0,
        sensor_restarted: false,
        sensor_late: 0,
        drive: DriveStatus {
            phase: DrivePhase::Failed,
            state: None,
            torque_enabled: false,
            fault: Some(ActuatorFault::LinkLost),
            torque_actual_nm: 0.0,
            position_counts: 0,
            voltage_enabled: false,
            identity: None,
        },
    };
}

/// The power the loop wants for a drive; the implementation runs the CiA 402 sequencing towards it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Power {
    Off,
    On,
    QuickStop,
    /// Once: clear the latched fault and reset a faulted drive (does not re-enable).
    FaultReset,
}

/// One axis' command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveCommand {
    pub power: Power,
    /// Motor torque (Nm); sent only while the drive is torque-enabled, non-finite values send zero.
    pub torque_nm: f64,
}

/// How the transport fared in one half of a cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LinkReport {
    /// Sending or receiving failed.
    pub error: bool,
    /// `end_cycle` only, while the drive runs: from this cycle's sensor input arriving to the command sent
    /// (the kernel's receive stamp where the transport has one and was asked to use it).
    pub input_to_command_ns: Option<u64>,
}

/// The actuators below the loop. One cycle: `begin_cycle` (trigger sampling, gather the inputs until the
/// configured deadline), `feedback` per axis, `set_command` per axis, `end_cycle` (send the commands).
///
/// `set_command` takes effect at once for `power` (a change starts the drive's sequencing now, and
/// `FaultReset` acts once per call); the torque is what `end_cycle` sends. `feedback` is refreshed by both
/// `begin_cycle` and `end_cycle`.
pub trait ActuatorIo {
    /// Axes served, at most [`MAX_AXES`].
    fn axes(&self) -> usize;
    /// `now_ns`: the cycle's grid time.
    fn begin_cycle(&mut self, now_ns: u64) -> LinkReport;
    /// [`Feedback::DISCONNECTED`] for an axis this implementation does not have.
    fn feedback(&self, axis: Axis) -> &Feedback;
    /// Ignored for an axis this implementation does not have.
    fn set_command(&mut self, axis: Axis, command: DriveCommand);
    fn end_cycle(&mut self, now_ns: u64) -> LinkReport;
    /// Clean stop, once the drive is off: tell it to stop supervising the master, then stop whatever
    /// keeps that supervision fed (CANopen: 0x1016:1 = 0, then no more heartbeat). Called every cycle of
    /// a stop; the default has nothing to release.
    fn request_release(&mut self) {}
    /// The release is done (or there was none).
    fn released(&self) -> bool {
        true
    }
    /// Put every frame sent and received on `tap` from now on (it keeps them only while a recording asks:
    /// `FrameTap::start`). Start-up only; the default has no wire to show.
    fn tap_frames(&mut self, _tap: Arc<FrameTap>) {}
}
