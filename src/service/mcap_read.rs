//! Not on the 1 kHz path (plots, tests, tools). Reads one axis' telemetry back from a sead MCAP recording
//! (`service::mcap_recorder`'s topics and messages), front to back without the summary, so a file cut by a
//! SIGKILL is read up to its last complete chunk and says where it stopped.

use crate::io::actuator::Axis;
use crate::service::mcap_messages::{TelemetryMessage, telemetry_topic};

/// The numbers a telemetry plot needs from one message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TelemetryPoint {
    pub cycle: u64,
    pub t_s: f64,
    pub ref_n: f64,
    pub force_n: f64,
    pub cmd_nm: f64,
    pub alpha_hat: f64,
}

/// One axis' telemetry as far as the file could be read.
#[derive(Clone, Debug, PartialEq)]
pub struct TelemetryRead {
    pub points: Vec<TelemetryPoint>,
    /// Why reading stopped before the file's end (a recording that was not finished), if it did.
    pub cut: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum McapReadError {
    #[error("not an MCAP file: {0}")]
    NotMcap(mcap::McapError),
    #[error("{topic} message {sequence}: {error}")]
    Message {
        topic: String,
        sequence: u32,
        error: serde_json::Error,
    },
    #[error("no {0} messages")]
    NoTelemetry(String),
}

/// Read `axis`' telemetry from the bytes of a recording (finished or cut).
pub fn read_telemetry(mcap: &[u8], axis: Axis) -> Result<TelemetryRead, McapReadError> {
    let topic = telemetry_topic(axis);
    let stream =
        mcap::MessageStream::new_with_options(mcap, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(McapReadError::NotMcap)?;
    let mut points = Vec::new();
    let mut cut = None;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                cut = Some(e.to_string());
                break;
            }
        };
        if m.channel.topic != topic {
            continue;
        }
        let t: TelemetryMessage<'_> =
            serde_json::from_slice(&m.data).map_err(|error| McapReadError::Message {
                topic: topic.clone(),
                sequence: m.sequence,
                error,
            })?;
        points.push(TelemetryPoint {
            cycle: t.cycle,
            t_s: t.t_s,
            ref_n: t.ref_n,
            force_n: t.force_n,
            cmd_nm: t.cmd_nm,
            alpha_hat: t.alpha_hat,
        });
    }
    if cut.is_none() && !mcap.ends_with(mcap::MAGIC) {
        cut = Some("no summary or end magic: the recording was not finished".into());
    }
    if points.is_empty() {
        return Err(McapReadError::NoTelemetry(topic));
    }
    Ok(TelemetryRead { points, cut })
}

/// Every message of `topic` (JSON) as `T`, front to back, as far as the file could be read (finished or
/// cut): the raw frames (`service::mcap_frames`) and any other JSON channel.
pub fn read_topic<T: serde::de::DeserializeOwned>(
    mcap: &[u8],
    topic: &str,
) -> Result<Vec<T>, McapReadError> {
    let stream =
        mcap::MessageStream::new_with_options(mcap, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(McapReadError::NotMcap)?;
    let mut out = Vec::new();
    for m in stream {
        let Ok(m) = m else { break };
        if m.channel.topic != topic {
            continue;
        }
        out.push(
            serde_json::from_slice(&m.data).map_err(|error| McapReadError::Message {
                topic: topic.to_string(),
                sequence: m.sequence,
                error,
            })?,
        );
    }
    Ok(out)
}
