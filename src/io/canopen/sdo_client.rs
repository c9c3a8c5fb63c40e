//! 1 kHz path. SDO client, sans-IO: one transfer at a time (expedited or segmented, upload or download),
//! driven by `handle` (a received SDO response) and `poll` (sends the pending request, checks the timeout).
//! The payload lives in a fixed buffer; nothing allocates.

use super::NodeId;
use super::sdo::{
    Expedited, Initiate, ObjAddr, SdoAbort, SdoCodecError, SdoRequest, SdoResponse, Segment,
};
use crate::io::can::{CanFrame, Outbox};

/// Largest value the client moves in one transfer.
pub const SDO_BUF_LEN: usize = 64;

/// Why a transfer failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SdoError {
    #[error("SDO {index:#06x}:{sub} aborted by the server: {abort}", index = .addr.index, sub = .addr.sub)]
    Aborted { addr: ObjAddr, abort: SdoAbort },
    #[error("SDO {index:#06x}:{sub} timed out", index = .addr.index, sub = .addr.sub)]
    Timeout { addr: ObjAddr },
    #[error("SDO {index:#06x}:{sub}: protocol error ({abort})", index = .addr.index, sub = .addr.sub)]
    Protocol { addr: ObjAddr, abort: SdoAbort },
    #[error("SDO response does not decode: {0}")]
    Codec(#[from] SdoCodecError),
    #[error("an SDO transfer is already in progress")]
    Busy,
    #[error("SDO value of {0} bytes exceeds the client buffer or is empty")]
    BadLength(usize),
}

/// A finished transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdoDone {
    Downloaded {
        addr: ObjAddr,
    },
    /// The value is in [`SdoClient::data`].
    Uploaded {
        addr: ObjAddr,
        len: usize,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    Idle,
    /// Initiate sent, waiting for its response.
    DownloadInit,
    DownloadSeg {
        toggle: bool,
        offset: usize,
    },
    UploadInit,
    UploadSeg {
        toggle: bool,
        expected: Option<u32>,
    },
}

#[derive(Clone, Debug)]
pub struct SdoClient {
    node: NodeId,
    timeout_ns: u64,
    stage: Stage,
    addr: ObjAddr,
    buf: [u8; SDO_BUF_LEN],
    len: usize,
    pending: Option<CanFrame>,
    deadline_ns: u64,
    result: Option<Result<SdoDone, SdoError>>,
}

impl SdoClient {
    pub fn new(node: NodeId, timeout_ns: u64) -> Self {
        Self {
            node,
            timeout_ns,
            stage: Stage::Idle,
            addr: ObjAddr::new(0, 0),
            buf: [0; SDO_BUF_LEN],
            len: 0,
            pending: None,
            deadline_ns: 0,
            result: None,
        }
    }

    pub fn is_busy(&self) -> bool {
        self.stage != Stage::Idle
    }

    /// Starts writing `data` to `addr` (expedited up to 4 bytes, segmented above).
    pub fn start_download(
        &mut self,
        addr: ObjAddr,
        data: &[u8],
        now_ns: u64,
    ) -> Result<(), SdoError> {
        if self.is_busy() {
            return Err(SdoError::Busy);
        }
        if data.is_empty() || data.len() > SDO_BUF_LEN {
            return Err(SdoError::BadLength(data.len()));
        }
        self.begin(addr);
        self.buf[..data.len()].copy_from_slice(data);
        self.len = data.len();
        let init = match Expedited::new(data) {
            Some(e) => Initiate::Expedited(e),
            None => Initiate::Segmented {
                size: Some(data.len() as u32),
            },
        };
        self.stage = Stage::DownloadInit;
        self.send(SdoRequest::InitiateDownload { addr, init }, now_ns);
        Ok(())
    }

    /// Starts reading `addr`.
    pub fn start_upload(&mut self, addr: ObjAddr, now_ns: u64) -> Result<(), SdoError> {
        if self.is_busy() {
            return Err(SdoError::Busy);
        }
        self.begin(addr);
        self.len = 0;
        self.stage = Stage::UploadInit;
        self.send(SdoRequest::InitiateUpload { addr }, now_ns);
        Ok(())
    }

    /// The bytes of the last finished upload.
    pub fn data(&self) -> &[u8] {
        &self.buf[..self.len]
    }

    /// The outcome of the last transfer, once (then `None` until the next one finishes).
    pub fn take_result(&mut self) -> Option<Result<SdoDone, SdoError>> {
        self.result.take()
    }

    fn begin(&mut self, addr: ObjAddr) {
        self.addr = addr;
        self.result = None;
    }

    fn send(&mut self, req: SdoRequest, now_ns: u64) {
        self.pending = Some(req.to_frame(self.node));
        self.deadline_ns = now_ns.saturating_add(self.timeout_ns);
    }

    fn finish(&mut self, r: Result<SdoDone, SdoError>) {
        self.stage = Stage::Idle;
        self.result = Some(r);
    }

    /// Ends the transfer with an error and tells the server why.
    fn fail(&mut self, error: SdoError, abort: SdoAbort, now_ns: u64) {
        self.send(
            SdoRequest::Abort {
                addr: self.addr,
                abort,
            },
            now_ns,
        );
        self.finish(Err(error));
    }

    /// Moves the pending request (if any) into `out` and enforces the timeout.
    pub fn poll<const N: usize>(&mut self, now_ns: u64, out: &mut Outbox<N>) {
        if self.is_busy() && self.pending.is_none() && now_ns >= self.deadline_ns {
            let addr = self.addr;
            self.fail(SdoError::Timeout { addr }, SdoAbort::Timeout, now_ns);
        }
        if let Some(f) = self.pending.take() {
            out.push(f);
        }
    }

    /// Feeds the data bytes of a frame received on 0x580 + node id.
    pub fn handle(&mut self, data: &[u8], now_ns: u64) {
        if !self.is_busy() {
            return; // late or unsolicited response
        }
        let resp = match SdoResponse::from_bytes(data) {
            Ok(r) => r,
            Err(e) => {
                self.fail(e.into(), SdoAbort::BadCommandSpecifier, now_ns);
                return;
            }
        };
        let addr = self.addr;
        let protocol = |abort| SdoError::Protocol { addr, abort };
        match (self.stage, resp) {
            (_, SdoResponse::Abort { abort, .. }) => {
                self.finish(Err(SdoError::Aborted { addr, abort }))
            }
            (Stage::DownloadInit, SdoResponse::InitiateDownload { addr: a }) if a == addr => {
                if self.len <= 4 {
                    self.finish(Ok(SdoDone::Downloaded { addr }));
                } else {
                    self.send_download_segment(false, 0, now_ns);
                }
            }
            (Stage::DownloadSeg { toggle, offset }, SdoResponse::DownloadSegment { toggle: t }) => {
                if t != toggle {
                    self.fail(
                        protocol(SdoAbort::ToggleNotAlternated),
                        SdoAbort::ToggleNotAlternated,
                        now_ns,
                    );
                } else if offset >= self.len {
                    self.finish(Ok(SdoDone::Downloaded { addr }));
                } else {
                    self.send_download_segment(!toggle, offset, now_ns);
                }
            }
            (Stage::UploadInit, SdoResponse::InitiateUpload { addr: a, init }) if a == addr => {
                match init {
                    Initiate::Expedited(e) => {
                        let d = e.data();
                        self.buf[..d.len()].copy_from_slice(d);
                        self.len = d.len();
                        self.finish(Ok(SdoDone::Uploaded { addr, len: d.len() }));
                    }
                    Initiate::Segmented { size } => {
                        if size.is_some_and(|s| s as usize > SDO_BUF_LEN) {
                            self.fail(
                                protocol(SdoAbort::OutOfMemory),
                                SdoAbort::OutOfMemory,
                                now_ns,
                            );
                            return;
                        }
                        self.stage = Stage::UploadSeg {
                            toggle: false,
                            expected: size,
                        };
                        self.send(SdoRequest::UploadSegment { toggle: false }, now_ns);
                    }
                }
            }
            (
                Stage::UploadSeg { toggle, expected },
                SdoResponse::UploadSegment {
                    toggle: t,
                    seg,
                    last,
                },
            ) => {
                if t != toggle {
                    self.fail(
                        protocol(SdoAbort::ToggleNotAlternated),
                        SdoAbort::ToggleNotAlternated,
                        now_ns,
                    );
                    return;
                }
                let d = seg.data();
                if self.len + d.len() > SDO_BUF_LEN {
                    self.fail(
                        protocol(SdoAbort::OutOfMemory),
                        SdoAbort::OutOfMemory,
                        now_ns,
                    );
                    return;
                }
                self.buf[self.len..self.len + d.len()].copy_from_slice(d);
                self.len += d.len();
                if !last {
                    self.stage = Stage::UploadSeg {
                        toggle: !toggle,
                        expected,
                    };
                    self.send(SdoRequest::UploadSegment { toggle: !toggle }, now_ns);
                } else if expected.is_some_and(|s| s as usize != self.len) {
                    self.fail(
                        protocol(SdoAbort::LengthMismatch),
                        SdoAbort::LengthMismatch,
                        now_ns,
                    );
                } else {
                    let len = self.len;
                    self.finish(Ok(SdoDone::Uploaded { addr, len }));
                }
            }
            _ => self.fail(
                protocol(SdoAbort::BadCommandSpecifier),
                SdoAbort::BadCommandSpecifier,
                now_ns,
            ),
        }
    }

    fn send_download_segment(&mut self, toggle: bool, offset: usize, now_ns: u64) {
        let (seg, n) = Segment::from_prefix(&self.buf[offset..self.len]);
        let end = offset + n;
        let last = end == self.len;
        self.stage = Stage::DownloadSeg {
            toggle,
            offset: end,
        };
        self.send(SdoRequest::DownloadSegment { toggle, seg, last }, now_ns);
    }
}
