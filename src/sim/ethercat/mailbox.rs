//! The mailbox protocol layer: the 6-byte mailbox header (ETG.1000.4 §5.6) and a CoE SDO server
//! (ETG.1000.6 §5.6.2): expedited, normal and segmented download and upload, abort transfer, and an
//! SDO Information error answer. Objects come from the [`EscApplication`]; abort codes are the
//! CANopen ones of [`SdoAbort`], shared with the CAN face.
//!
//! Runs inside [`Esc`](super::Esc) when SM0 becomes full; fixed buffers, no allocation.

use super::EscApplication;
use crate::io::canopen::sdo::SdoAbort;

/// Mailbox header length.
pub const MBX_HEADER: usize = 6;
/// Largest mailbox (SM0/SM1 size) the server handles.
pub const MAX_MAILBOX: usize = 512;
/// Largest object value (segmented transfers).
pub const MAX_SDO: usize = 512;

/// Mailbox types (header byte 5, low nibble).
pub const MBX_TYPE_ERR: u8 = 0x00;
pub const MBX_TYPE_COE: u8 = 0x03;

/// Mailbox error details (ETG.1000.4 Table 30).
pub const MBXERR_SYNTAX: u16 = 0x0001;
pub const MBXERR_UNSUPPORTED_PROTOCOL: u16 = 0x0002;
pub const MBXERR_SERVICE_NOT_SUPPORTED: u16 = 0x0004;
pub const MBXERR_SIZE_TOO_SHORT: u16 = 0x0006;
pub const MBXERR_INVALID_SIZE: u16 = 0x0008;

/// CoE services (CoE header bits 12-15).
pub const COE_EMERGENCY: u8 = 1;
pub const COE_SDO_REQUEST: u8 = 2;
pub const COE_SDO_RESPONSE: u8 = 3;
pub const COE_SDO_INFO: u8 = 8;

/// CoE header + SDO command + index + sub-index + 4 data bytes.
const SDO_LEN: usize = 10;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Transfer {
    Idle,
    /// Segmented upload of `len` bytes in `buf`, `done` sent, next toggle expected.
    Upload {
        index: u16,
        sub: u8,
        len: usize,
        done: usize,
        toggle: bool,
    },
    /// Segmented download of `len` bytes into `buf`, `done` received.
    Download {
        index: u16,
        sub: u8,
        len: usize,
        done: usize,
        toggle: bool,
    },
}

/// Counts of what the server answered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MailboxStats {
    pub requests: u64,
    pub aborts: u64,
    pub mailbox_errors: u64,
}

/// The CoE SDO server with its transfer state.
#[derive(Debug)]
pub struct CoeServer {
    transfer: Transfer,
    buf: [u8; MAX_SDO],
    counter: u8,
    pub stats: MailboxStats,
}

impl Default for CoeServer {
    fn default() -> Self {
        Self::new()
    }
}

impl CoeServer {
    pub fn new() -> Self {
        Self {
            transfer: Transfer::Idle,
            buf: [0; MAX_SDO],
            counter: 0,
            stats: MailboxStats::default(),
        }
    }

    /// Forget a transfer in progress (AL state back to INIT).
    pub fn reset(&mut self) {
        self.transfer = Transfer::Idle;
    }

    /// Handle one mailbox written by the MainDevice (`req`, the whole SM0 buffer) and write the answer,
    /// header included, into `out` (the SM1 size). Returns the answer's length, `None` for no answer.
    pub fn handle<A: EscApplication + ?Sized>(
        &mut self,
        req: &[u8],
        out: &mut [u8],
        app: &mut A,
    ) -> Option<usize> {
        self.stats.requests += 1;
        let (Some(hdr), true) = (req.get(..MBX_HEADER), out.len() >= MBX_HEADER + SDO_LEN) else {
            return None;
        };
        let len = usize::from(u16::from_le_bytes([hdr[0], hdr[1]]));
        let ty = hdr[5] & 0x0F;
        let Some(body) = req.get(MBX_HEADER..MBX_HEADER + len) else {
            return Some(self.mailbox_error(out, MBXERR_INVALID_SIZE));
        };
        if ty != MBX_TYPE_COE {
            return Some(self.mailbox_error(out, MBXERR_UNSUPPORTED_PROTOCOL));
        }
        if body.len() < 2 {
            return Some(self.mailbox_error(out, MBXERR_SIZE_TOO_SHORT));
        }
        let service = body[1] >> 4;
        match service {
            COE_SDO_REQUEST => self.sdo(body, out, app),
            COE_SDO_INFO => Some(self.sdo_info_error(out)),
            _ => Some(self.mailbox_error(out, MBXERR_SERVICE_NOT_SUPPORTED)),
        }
    }

    fn next_counter(&mut self) -> u8 {
        self.counter = if self.counter >= 7 {
            1
        } else {
            self.counter + 1
        };
        self.counter
    }

    fn header(&mut self, out: &mut [u8], len: usize, ty: u8) {
        let c = self.next_counter();
        out[0..2].copy_from_slice(&(len as u16).to_le_bytes());
        out[2..4].copy_from_slice(&0u16.to_le_bytes());
        out[4] = 0;
        out[5] = ty | (c << 4);
    }

    fn mailbox_error(&mut self, out: &mut [u8], detail: u16) -> usize {
        self.stats.mailbox_errors += 1;
        self.header(out, 4, MBX_TYPE_ERR);
        out[6..8].copy_from_slice(&0x0001u16.to_le_bytes());
        out[8..10].copy_from_slice(&detail.to_le_bytes());
        MBX_HEADER + 4
    }

    fn sdo_info_error(&mut self, out: &mut [u8]) -> usize {
        self.header(out, 12, MBX_TYPE_COE);
        out[6..8].copy_from_slice(&(u16::from(COE_SDO_INFO) << 12).to_le_bytes());
        out[8] = 0x07; // SDO Information error request
        out[9] = 0;
        out[10..12].copy_from_slice(&0u16.to_le_bytes());
        out[12..16].copy_from_slice(&SdoAbort::BadCommandSpecifier.code().to_le_bytes());
        MBX_HEADER + 10
    }

    /// An SDO response frame: CoE header, command, index, sub-index; returns the data area offset.
    fn sdo_head(&mut self, out: &mut [u8], mbx_len: usize, cmd: u8, index: u16, sub: u8) {
        self.header(out, mbx_len, MBX_TYPE_COE);
        out[6..8].copy_from_slice(&(u16::from(COE_SDO_RESPONSE) << 12).to_le_bytes());
        out[8] = cmd;
        out[9..11].copy_from_slice(&index.to_le_bytes());
        out[11] = sub;
        out[12..16].fill(0);
    }

    fn abort(&mut self, out: &mut [u8], index: u16, sub: u8, code: SdoAbort) -> usize {
        self.stats.aborts += 1;
        self.transfer = Transfer::Idle;
        self.header(out, SDO_LEN, MBX_TYPE_COE);
        out[6..8].copy_from_slice(&(u16::from(COE_SDO_REQUEST) << 12).to_le_bytes());
        out[8] = 0x80;
        out[9..11].copy_from_slice(&index.to_le_bytes());
        out[11] = sub;
        out[12..16].copy_from_slice(&code.code().to_le_bytes());
        MBX_HEADER + SDO_LEN
    }

    fn sdo<A: EscApplication + ?Sized>(
        &mut self,
        body: &[u8],
        out: &mut [u8],
        app: &mut A,
    ) -> Option<usize> {
        let Some(&cmd) = body.get(2) else {
            return Some(self.mailbox_error(out, MBXERR_SIZE_TOO_SHORT));
        };
        let ccs = cmd >> 5;
        // Segment requests carry no index; everything else has the full 10 bytes.
        if body.len() < SDO_LEN && !matches!(ccs, 0 | 3) {
            return Some(self.mailbox_error(out, MBXERR_SIZE_TOO_SHORT));
        }
        let index = body
            .get(3..5)
            .map_or(0, |b| u16::from_le_bytes([b[0], b[1]]));
        let sub = body.get(5).copied().unwrap_or(0);
        let max_out = out.len();
        match ccs {
            // Initiate download.
            1 => {
                self.transfer = Transfer::Idle;
                if cmd & 0x10 != 0 {
                    return Some(self.abort(out, index, sub, SdoAbort::UnsupportedAccess));
                }
                let data = &body[6..10];
                let result = if cmd & 0x02 != 0 {
                    let n = usize::from((cmd >> 2) & 0x03);
                    let size = if cmd & 0x01 != 0 { 4 - n } else { 4 };
                    app.sdo_write(index, sub, &data[..size])
                } else {
                    let size = u32::from_le_bytes([data[0], data[1], data[2], data[3]]) as usize;
                    let here = &body[SDO_LEN..];
                    if size <= here.len() {
                        app.sdo_write(index, sub, &here[..size])
                    } else if size <= MAX_SDO {
                        self.buf[..here.len()].copy_from_slice(here);
                        self.transfer = Transfer::Download {
                            index,
                            sub,
                            len: size,
                            done: here.len(),
                            toggle: false,
                        };
                        Ok(())
                    } else {
                        Err(SdoAbort::OutOfMemory)
                    }
                };
                Some(match result {
                    Ok(()) => {
                        self.sdo_head(out, SDO_LEN, 0x60, index, sub);
                        MBX_HEADER + SDO_LEN
                    }
                    Err(e) => self.abort(out, index, sub, e),
                })
            }
            // Download segment.
            0 => {
                let Transfer::Download {
                    index,
                    sub,
                    len,
                    done,
                    toggle,
                } = self.transfer
                else {
                    return Some(self.abort(out, index, sub, SdoAbort::BadCommandSpecifier));
                };
                if (cmd & 0x10 != 0) != toggle {
                    return Some(self.abort(out, index, sub, SdoAbort::ToggleNotAlternated));
                }
                let mut seg = body.len().saturating_sub(3);
                if seg == 7 {
                    seg -= usize::from((cmd >> 1) & 0x07);
                }
                let data = body.get(3..3 + seg).unwrap_or(&[]);
                if done + data.len() > len {
                    return Some(self.abort(out, index, sub, SdoAbort::LengthTooHigh));
                }
                self.buf[done..done + data.len()].copy_from_slice(data);
                let done = done + data.len();
                let last = cmd & 0x01 != 0;
                if last {
                    self.transfer = Transfer::Idle;
                    if done != len {
                        return Some(self.abort(out, index, sub, SdoAbort::LengthTooLow));
                    }
                    if let Err(e) = app.sdo_write(index, sub, &self.buf[..len]) {
                        return Some(self.abort(out, index, sub, e));
                    }
                } else {
                    self.transfer = Transfer::Download {
                        index,
                        sub,
                        len,
                        done,
                        toggle: !toggle,
                    };
                }
                self.sdo_head(out, SDO_LEN, 0x20 | (cmd & 0x10), 0, 0);
                Some(MBX_HEADER + SDO_LEN)
            }
            // Initiate upload.
            2 => {
                self.transfer = Transfer::Idle;
                if cmd & 0x10 != 0 {
                    return Some(self.abort(out, index, sub, SdoAbort::UnsupportedAccess));
                }
                let len = match app.sdo_read(index, sub, &mut self.buf) {
                    Ok(len) => len.min(MAX_SDO),
                    Err(e) => return Some(self.abort(out, index, sub, e)),
                };
                if len <= 4 {
                    let n = (4 - len) as u8;
                    self.sdo_head(out, SDO_LEN, 0x43 | (n << 2), index, sub);
                    out[12..12 + len].copy_from_slice(&self.buf[..len]);
                    Some(MBX_HEADER + SDO_LEN)
                } else if MBX_HEADER + SDO_LEN + len <= max_out {
                    self.sdo_head(out, SDO_LEN + len, 0x41, index, sub);
                    out[12..16].copy_from_slice(&(len as u32).to_le_bytes());
                    out[16..16 + len].copy_from_slice(&self.buf[..len]);
                    Some(MBX_HEADER + SDO_LEN + len)
                } else {
                    // Segmented: the initiate response carries the size only.
                    self.sdo_head(out, SDO_LEN, 0x41, index, sub);
                    out[12..16].copy_from_slice(&(len as u32).to_le_bytes());
                    self.transfer = Transfer::Upload {
                        index,
                        sub,
                        len,
                        done: 0,
                        toggle: false,
                    };
                    Some(MBX_HEADER + SDO_LEN)
                }
            }
            // Upload segment.
            3 => {
                let Transfer::Upload {
                    index,
                    sub,
                    len,
                    done,
                    toggle,
                } = self.transfer
                else {
                    return Some(self.abort(out, index, sub, SdoAbort::BadCommandSpecifier));
                };
                if (cmd & 0x10 != 0) != toggle {
                    return Some(self.abort(out, index, sub, SdoAbort::ToggleNotAlternated));
                }
                let room = max_out - MBX_HEADER - 3;
                let chunk = (len - done).min(room);
                let last = done + chunk == len;
                let unused = if chunk < 7 { (7 - chunk) as u8 } else { 0 };
                let mut c = (cmd & 0x10) | (unused << 1);
                if last {
                    c |= 0x01;
                }
                let mbx_len = 3 + chunk.max(7);
                self.header(out, mbx_len, MBX_TYPE_COE);
                out[6..8].copy_from_slice(&(u16::from(COE_SDO_RESPONSE) << 12).to_le_bytes());
                out[8] = c;
                out[9..9 + chunk.max(7)].fill(0);
                out[9..9 + chunk].copy_from_slice(&self.buf[done..done + chunk]);
                self.transfer = if last {
                    Transfer::Idle
                } else {
                    Transfer::Upload {
                        index,
                        sub,
                        len,
                        done: done + chunk,
                        toggle: !toggle,
                    }
                };
                Some(MBX_HEADER + mbx_len)
            }
            // Abort from the MainDevice: no answer.
            4 => {
                self.transfer = Transfer::Idle;
                None
            }
            _ => Some(self.abort(out, index, sub, SdoAbort::BadCommandSpecifier)),
        }
    }
}
