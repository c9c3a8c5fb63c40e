//! sead-bridge: sead's live view, in a process of its own. A client of sead's control socket (no real-time
//! duty, none of sead's locked memory; every command goes through the socket's permissions, validation
//! and lease) that serves the Foxglove WebSocket protocol and, with the `zenoh` feature, ROS 2 messages on
//! zenoh. The faces (`face::Face`) are the outside views, on the same telemetry, status and events.
//!
//! - `config` — `--config FILE` → validated `Settings`
//! - `wire` — sead's socket format (the `sead-wire` crate) as the bridge reads it; `sead_client` — the
//!   socket's client; `relay` — the faces' one way to command sead
//! - `bridge` — subscription + status poll, reconnect with `backoff`; `gaps`, `events` — pure counters
//! - `face`, `foxglove_face`, `params` — the faces and the parameters they show; `frames` (pure: topics,
//!   schemas, lines, who wants them) and `frame_feed` (the frames connection, open while asked)
//! - `zenoh_face` (feature `zenoh`), `ros_msgs` (its CDR messages), `commander` (one network commander
//!   at a time, under sead's lease)

pub mod backoff;
pub mod bridge;
pub mod commander;
pub mod config;
pub mod events;
pub mod face;
pub mod foxglove_face;
pub mod frame_feed;
pub mod frames;
pub mod gaps;
pub mod params;
pub mod relay;
pub mod ros_msgs;
pub mod sead_client;
pub mod wire;
#[cfg(feature = "zenoh")]
pub mod zenoh_face;
