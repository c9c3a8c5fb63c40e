//! 1 kHz path. The CAN transport layer: the frame type, the one bus trait (the seam below the protocols),
//! the outbox, candump logs, and the transports (SocketCAN, in-process). The embedded simulator's `SimBus`
//! is another [`Bus`].
//!
//! Sans-IO: the protocol types (`io::canopen`, `io::sensor`) take frames and the time (`now_ns`) in and put
//! frames into an [`Outbox`]; only [`socketcan`] and [`inproc`] move them. One cycle by hand, generic over
//! any [`Bus`] (the daemon's loop does this through `io::can_actuators::CanActuators`):
//!
//! ```no_run
//! use sead::io::canopen::master::{DriveConfig, DriveMaster};
//! use sead::io::canopen::nmt::encode_sync;
//! use sead::io::sensor::{Linear, SensorDecoder, SensorLayout, SensorScaling, SHIPPED_DBC};
//! use sead::io::can::{Bus, BusEvent, InProcBus, Outbox};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let (mut bus, _sim_side) = InProcBus::pair(64);
//! let layout = SensorLayout::from_dbc(SHIPPED_DBC)?; // start-up: parse once
//! let lin = |scale| Linear { scale, offset: 0.0 };
//! let params = SensorScaling {
//!     can_id: 0x120,
//!     encoder: lin(1e-4),
//!     spring: lin(0.25),
//!     joint: lin(1e-3),
//!     spring_adc_range: (10, 4085),
//!     joint_adc_range: (10, 4085),
//! };
//! let mut sensor = SensorDecoder::new(layout, params)?;
//! let mut drive = DriveMaster::new(DriveConfig { enable_on_start: true, ..DriveConfig::default() });
//! let mut out = Outbox::<16>::new();
//! let now_ns = 0; // from the loop's clock
//! bus.send(&encode_sync())?;
//! while let Some(rx) = bus.try_recv()? {
//!     match rx.event {
//!         BusEvent::Frame(f) if sensor.is_sensor_frame(&f) => {
//!             let _sample = sensor.decode(&f); // force, angles, lost-sample count, or a typed error
//!         }
//!         ev => drive.handle(&ev, now_ns),
//!     }
//! }
//! drive.set_target_torque_nm(0.01);
//! drive.poll(now_ns, &mut out); // start-up traffic, then one RPDO1
//! out.flush_to(&mut bus)?;
//! let _status = drive.status();
//! # Ok(())
//! # }
//! ```

pub mod candump;
pub mod error_frame;
pub mod frame;
pub mod inproc;
pub mod outbox;
pub mod socketcan;

pub use frame::{CanFrame, FrameError};
pub use inproc::InProcBus;
pub use outbox::Outbox;
pub use socketcan::{SocketCanBus, SocketCanOptions};

use core::time::Duration;

/// What the controller of a CAN interface reported in an error frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CanErrorKind {
    BusOff,
    ErrorPassive,
    ErrorWarning,
    LostArbitration,
    NoAck,
    Protocol,
    ControllerRestarted,
    Other,
}

impl CanErrorKind {
    pub const ALL: [CanErrorKind; 8] = [
        CanErrorKind::BusOff,
        CanErrorKind::ErrorPassive,
        CanErrorKind::ErrorWarning,
        CanErrorKind::LostArbitration,
        CanErrorKind::NoAck,
        CanErrorKind::Protocol,
        CanErrorKind::ControllerRestarted,
        CanErrorKind::Other,
    ];

    /// The name an error event is recorded and shown under ("bus-off").
    pub fn name(self) -> &'static str {
        match self {
            CanErrorKind::BusOff => "bus-off",
            CanErrorKind::ErrorPassive => "error-passive",
            CanErrorKind::ErrorWarning => "error-warning",
            CanErrorKind::LostArbitration => "lost-arbitration",
            CanErrorKind::NoAck => "no-ack",
            CanErrorKind::Protocol => "protocol",
            CanErrorKind::ControllerRestarted => "controller-restarted",
            CanErrorKind::Other => "other",
        }
    }
}

/// One thing read from the bus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BusEvent {
    Frame(CanFrame),
    Error(CanErrorKind),
}

/// A received event and, where the transport has one, its kernel receive timestamp (ns, CLOCK_REALTIME
/// for SocketCAN, the simulated clock for the in-process bus).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Received {
    pub event: BusEvent,
    pub timestamp_ns: Option<u64>,
}

/// Why a transport call failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("the transmit queue is full")]
    TxFull,
    #[error("the interface is down or gone")]
    Down,
    #[error("bus I/O failed: {0}")]
    Io(#[from] std::io::Error),
    #[error("cannot open CAN interface {iface}: {source}")]
    Open {
        iface: String,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "cannot open CAN interface {iface}: this kernel has no CAN support (AF_CAN unavailable)"
    )]
    NoKernelSupport { iface: String },
}

/// The seam between the protocol code and the world. Implemented by SocketCAN and by the in-process bus;
/// everything above it (daemon loop, simulator) is generic over it.
pub trait Bus {
    /// Queue one frame for transmission; never blocks.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError>;
    /// Take one received event if there is one; never blocks.
    fn try_recv(&mut self) -> Result<Option<Received>, BusError>;
    /// Wait at most `timeout` for something to read; `Ok(true)` when `try_recv` may return an event.
    fn wait(&mut self, timeout: Duration) -> Result<bool, BusError>;
}
