//! sead-wire: one definition of what crosses sead's process boundary, used by every producer and
//! consumer (sead, seactl, sead-bridge). Serde types and the schemas generated from them only: no runtime,
//! no dependency but serde, so a client does not compile sead (nalgebra, ethercrab) to speak to it.
//!
//! - [`request`] — the control socket's requests (`{"cmd":...}`, docs/control-socket.md) and the gain keys.
//! - [`reply`] — its replies and the `status` object.
//! - [`telemetry`] — the telemetry record: the one field list ([`telemetry_values!`]) from which the socket's
//!   telemetry line, the MCAP telemetry message, the CSV header and row, the MCAP and Foxglove JSON schemas
//!   and (in the bridge) the ROS 2 message's CDR layout are generated.
//!
//! sead validates (`service::protocol` turns a [`Request`] into the loop's command); this crate only has
//! the shapes. Architecture invariant: names no sead type; a shape sead holds in its own type (gain keys,
//! latency percentiles) is a type parameter with this crate's plain mirror as default (see [`reply`]).

pub mod compat;
pub mod reply;
pub mod request;
pub mod telemetry;

pub use reply::{AxisView, LeaseView, Percentiles, Reply, Status};
pub use request::{ForAxis, GainKeys, MAX_DECIMATION, MODES, Mode, Request};
pub use telemetry::{CSV_HEADER, TelemetryLine, TelemetryMessage, VALUES, ValueField};

#[cfg(test)]
mod tests;
