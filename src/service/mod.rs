//! Service side. The service side of the daemon: configuration, the process, the control socket and its wire
//! format, recording, systemd notification. May allocate and block; talks to the loop only through
//! `rt::channels`.

pub mod app;
pub mod bench;
pub mod config;
pub mod ethercat;
pub mod identity;
pub mod instance;
pub mod journal;
pub mod mcap_frames;
pub mod mcap_messages;
pub mod mcap_read;
pub mod mcap_recorder;
pub mod notify;
pub mod protocol;
pub mod record_sink;
pub mod recorder;
pub mod recording;
pub mod records;
pub mod replay;
pub mod server;
pub mod simulated;
pub mod state_log;
pub mod telemetry;
