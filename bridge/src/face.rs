//! Not real-time. A face is one way the bridge shows sead to the outside (Foxglove's WebSocket; zenoh with
//! the `zenoh` feature): it gets every sample at its decimation, the status and the events, and relays
//! commands only through [`crate::relay::Relay`], i.e. through the control socket.

use serde::Serialize;

use crate::events::Event;
use crate::wire::Telemetry;

/// sead's `status` object as it sent it.
pub type Status = serde_json::Map<String, serde_json::Value>;

/// What the bridge itself reports beside sead's status.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct BridgeStatus {
    /// The telemetry subscription is up.
    pub connected: bool,
    /// The decimation the bridge subscribed with (the faces' common divisor).
    pub subscribed_decimation: u32,
    /// Samples received since the bridge started, and samples sead sent that never arrived (gaps in `t_s`).
    pub telemetry_received: u64,
    pub telemetry_lost: u64,
    /// Connections to sead's socket made again after one was lost.
    pub reconnects: u64,
}

pub trait Face: Send + Sync {
    /// Its name in the bridge's log.
    fn name(&self) -> &'static str;
    /// It wants one sample per `decimation` cycles of each axis.
    fn decimation(&self) -> u32;
    /// One sample, and its JSON line as sead wrote it.
    fn telemetry(&self, sample: &Telemetry, json: &str);
    /// sead's status (at the bridge's status interval) and the bridge's own.
    fn status(&self, status: &Status, bridge: &BridgeStatus);
    fn event(&self, event: &Event);
}
