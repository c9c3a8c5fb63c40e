//! Everything that crosses the CAN bus: the frame type, the one bus trait (the IO seam), the sans-IO protocol
//! codecs and state machines (sensor board, CANopen master, CiA 402), candump logs, and the transports
//! (SocketCAN, in-process).

pub mod candump;
pub mod canopen;
pub mod error_frame;
pub mod frame;
pub mod inproc;
pub mod outbox;
pub mod sensor_board;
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
