//! Not real-time: a blocking client of sead's control socket (newline-delimited JSON, docs/control-socket.md):
//! every request the bridge makes is one sead validates like any other client's.

use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::time::Duration;

use crate::wire::{Reply, Request, Telemetry};

/// What the bridge sends: a [`Request`], or one addressed to an axis (`crate::wire::Addressed`).
pub trait Outgoing: serde::Serialize + std::fmt::Debug {}
impl<T: serde::Serialize + std::fmt::Debug> Outgoing for T {}

/// A reply not back within this is a broken connection (sead answers a loop command within cycles).
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(2);
/// Telemetry silent this long means sead has stopped publishing (it publishes every cycle).
pub const TELEMETRY_TIMEOUT: Duration = Duration::from_secs(2);

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("cannot connect to sead's socket {path}: {source}")]
    Connect {
        path: String,
        source: std::io::Error,
    },
    #[error("sead's socket: {0}")]
    Io(#[from] std::io::Error),
    #[error("sead closed the connection")]
    Closed,
    #[error("sead sent a line the bridge cannot read ({error}): {line}")]
    Unreadable { error: String, line: String },
    #[error("sead refused: {0}")]
    Refused(String),
}

/// One connection to sead.
pub struct SeadClient {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
    line: String,
}

impl SeadClient {
    pub fn connect(path: &Path) -> Result<Self, ClientError> {
        let stream = UnixStream::connect(path).map_err(|source| ClientError::Connect {
            path: path.display().to_string(),
            source,
        })?;
        stream.set_read_timeout(Some(REPLY_TIMEOUT))?;
        stream.set_write_timeout(Some(REPLY_TIMEOUT))?;
        let writer = stream.try_clone()?;
        Ok(Self {
            reader: BufReader::new(stream),
            writer,
            line: String::new(),
        })
    }

    /// Send one request and read its reply (an error reply is `Ok` with `ok: false`).
    pub fn request(&mut self, req: &impl Outgoing) -> Result<Reply, ClientError> {
        let mut text = serde_json::to_string(req).map_err(|e| ClientError::Unreadable {
            error: e.to_string(),
            line: format!("{req:?}"),
        })?;
        text.push('\n');
        self.writer.write_all(text.as_bytes())?;
        let line = self.read_line()?;
        serde_json::from_str(line).map_err(|e| ClientError::Unreadable {
            error: e.to_string(),
            line: line.to_string(),
        })
    }

    /// Turn this connection into a telemetry stream: one sample per `decimation` cycles of each axis.
    pub fn subscribe(mut self, decimation: u32) -> Result<TelemetryStream, ClientError> {
        let reply = self.request(&Request::Subscribe { decimation })?;
        if !reply.ok {
            return Err(ClientError::Refused(reply.error.unwrap_or_default()));
        }
        self.reader
            .get_ref()
            .set_read_timeout(Some(TELEMETRY_TIMEOUT))?;
        Ok(TelemetryStream { client: self })
    }

    /// Turn this connection into a stream of sead's raw frames (`subscribe-frames`): one line per frame
    /// the loop sends or receives, while it stays open.
    pub fn subscribe_frames(mut self) -> Result<FrameStream, ClientError> {
        let reply = self.request(&Request::SubscribeFrames {})?;
        if !reply.ok {
            return Err(ClientError::Refused(reply.error.unwrap_or_default()));
        }
        self.reader
            .get_ref()
            .set_read_timeout(Some(TELEMETRY_TIMEOUT))?;
        Ok(FrameStream { client: self })
    }

    /// Nothing unasked is waiting: sead has not hung up (EOF) or said goodbye (its idle message). A
    /// connection that fails this is dropped, so reading a byte of it to see costs nothing.
    pub fn is_open(&self) -> bool {
        if !self.reader.buffer().is_empty() || self.writer.set_nonblocking(true).is_err() {
            return false;
        }
        let mut byte = [0u8; 1];
        let quiet =
            matches!((&self.writer).read(&mut byte), Err(e) if e.kind() == ErrorKind::WouldBlock);
        self.writer.set_nonblocking(false).is_ok() && quiet
    }

    fn read_line(&mut self) -> Result<&str, ClientError> {
        self.line.clear();
        if self.reader.read_line(&mut self.line)? == 0 {
            return Err(ClientError::Closed);
        }
        Ok(self.line.trim_end())
    }
}

/// The telemetry lines of a subscribed connection.
pub struct TelemetryStream {
    client: SeadClient,
}

impl TelemetryStream {
    /// The next sample and its line as sead wrote it (faces forward the JSON unchanged).
    pub fn next_sample(&mut self) -> Result<(Telemetry, &str), ClientError> {
        let text = self.client.read_line()?;
        match serde_json::from_str(text) {
            Ok(s) => Ok((s, text)),
            Err(e) => Err(ClientError::Unreadable {
                error: e.to_string(),
                line: text.to_string(),
            }),
        }
    }
}

/// The frame lines of a `subscribe-frames` connection.
pub struct FrameStream {
    client: SeadClient,
}

impl FrameStream {
    /// The next frame line as sead wrote it.
    pub fn next_line(&mut self) -> Result<&str, ClientError> {
        self.client.read_line()
    }

    /// A handle on the same socket: its `shutdown` ends this stream from another thread (a blocked
    /// `next_line` returns `Closed`) without waiting for it.
    pub fn closer(&self) -> std::io::Result<UnixStream> {
        self.client.writer.try_clone()
    }
}
