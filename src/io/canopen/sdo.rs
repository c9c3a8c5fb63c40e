//! 1 kHz path (start-up transfers run inside the cycle). The SDO wire codec (CiA 301 §7.2.4.3): command
//! specifiers, toggle bits, expedited and segmented transfers and the abort frame, for both directions.
//! Shared by the master's SDO client and the simulator's SDO server. Block transfer is not supported
//! (answered with "bad command specifier").

use super::{NodeId, cob, std_frame};
use crate::io::can::CanFrame;

/// An object-dictionary address: index and sub-index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ObjAddr {
    pub index: u16,
    pub sub: u8,
}

impl ObjAddr {
    pub const fn new(index: u16, sub: u8) -> Self {
        Self { index, sub }
    }
}

/// SDO abort codes (CiA 301 Table 22). Codes this enum does not name are kept as `Other`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SdoAbort {
    #[error("toggle bit not alternated")]
    ToggleNotAlternated,
    #[error("SDO protocol timed out")]
    Timeout,
    #[error("client/server command specifier not valid or unknown")]
    BadCommandSpecifier,
    #[error("out of memory")]
    OutOfMemory,
    #[error("unsupported access to an object")]
    UnsupportedAccess,
    #[error("attempt to read a write-only object")]
    WriteOnly,
    #[error("attempt to write a read-only object")]
    ReadOnly,
    #[error("object does not exist in the object dictionary")]
    NoSuchObject,
    #[error("object cannot be mapped to the PDO")]
    NotMappable,
    #[error("the number and length of the objects to be mapped would exceed the PDO length")]
    PdoTooLong,
    #[error("general parameter incompatibility")]
    ParameterIncompatible,
    #[error("general internal incompatibility in the device")]
    DeviceIncompatible,
    #[error("access failed due to a hardware error")]
    Hardware,
    #[error("data type does not match, length of service parameter does not match")]
    LengthMismatch,
    #[error("data type does not match, length of service parameter too high")]
    LengthTooHigh,
    #[error("data type does not match, length of service parameter too low")]
    LengthTooLow,
    #[error("sub-index does not exist")]
    NoSuchSubIndex,
    #[error("invalid value for parameter (download only)")]
    InvalidValue,
    #[error("value of parameter written too high")]
    ValueTooHigh,
    #[error("value of parameter written too low")]
    ValueTooLow,
    #[error("general error")]
    General,
    #[error("data cannot be transferred or stored to the application")]
    CannotStore,
    #[error("data cannot be transferred or stored because of the present device state")]
    WrongDeviceState,
    #[error("SDO abort code {0:#010x}")]
    Other(u32),
}

const ABORTS: [(SdoAbort, u32); 23] = [
    (SdoAbort::ToggleNotAlternated, 0x0503_0000),
    (SdoAbort::Timeout, 0x0504_0000),
    (SdoAbort::BadCommandSpecifier, 0x0504_0001),
    (SdoAbort::OutOfMemory, 0x0504_0005),
    (SdoAbort::UnsupportedAccess, 0x0601_0000),
    (SdoAbort::WriteOnly, 0x0601_0001),
    (SdoAbort::ReadOnly, 0x0601_0002),
    (SdoAbort::NoSuchObject, 0x0602_0000),
    (SdoAbort::NotMappable, 0x0604_0041),
    (SdoAbort::PdoTooLong, 0x0604_0042),
    (SdoAbort::ParameterIncompatible, 0x0604_0043),
    (SdoAbort::DeviceIncompatible, 0x0604_0047),
    (SdoAbort::Hardware, 0x0606_0000),
    (SdoAbort::LengthMismatch, 0x0607_0010),
    (SdoAbort::LengthTooHigh, 0x0607_0012),
    (SdoAbort::LengthTooLow, 0x0607_0013),
    (SdoAbort::NoSuchSubIndex, 0x0609_0011),
    (SdoAbort::InvalidValue, 0x0609_0030),
    (SdoAbort::ValueTooHigh, 0x0609_0031),
    (SdoAbort::ValueTooLow, 0x0609_0032),
    (SdoAbort::General, 0x0800_0000),
    (SdoAbort::CannotStore, 0x0800_0020),
    (SdoAbort::WrongDeviceState, 0x0800_0022),
];

impl SdoAbort {
    pub fn code(self) -> u32 {
        if let Self::Other(c) = self {
            return c;
        }
        ABORTS
            .iter()
            .find(|(a, _)| *a == self)
            .map_or(0x0800_0000, |(_, c)| *c)
    }

    pub fn from_code(code: u32) -> Self {
        ABORTS
            .iter()
            .find(|(_, c)| *c == code)
            .map_or(Self::Other(code), |(a, _)| *a)
    }
}

/// Up to 4 bytes of an expedited transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Expedited {
    bytes: [u8; 4],
    len: u8,
    /// The frame gave the length (s = 1); without it all 4 bytes are carried and the object's own size
    /// says how many count.
    size_indicated: bool,
}

impl Expedited {
    /// `None` when `data` is empty or longer than 4 bytes.
    pub fn new(data: &[u8]) -> Option<Self> {
        if data.is_empty() || data.len() > 4 {
            return None;
        }
        let mut bytes = [0; 4];
        bytes[..data.len()].copy_from_slice(data);
        Some(Self {
            bytes,
            len: data.len() as u8,
            size_indicated: true,
        })
    }

    pub fn data(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    pub fn size_indicated(&self) -> bool {
        self.size_indicated
    }

    /// The value as a little-endian unsigned integer (zero-extended).
    pub fn as_u32(&self) -> u32 {
        u32::from_le_bytes(self.bytes)
    }
}

/// Up to 7 bytes of one segment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Segment {
    bytes: [u8; 7],
    len: u8,
}

impl Segment {
    /// `None` when `data` is longer than 7 bytes.
    pub fn new(data: &[u8]) -> Option<Self> {
        if data.len() > 7 {
            return None;
        }
        let mut bytes = [0; 7];
        bytes[..data.len()].copy_from_slice(data);
        Some(Self {
            bytes,
            len: data.len() as u8,
        })
    }

    /// The next segment of a longer value: its first (up to) 7 bytes, and how many that took.
    pub fn from_prefix(data: &[u8]) -> (Self, usize) {
        let n = data.len().min(7);
        let mut bytes = [0; 7];
        bytes[..n].copy_from_slice(&data[..n]);
        (
            Self {
                bytes,
                len: n as u8,
            },
            n,
        )
    }

    pub fn data(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

/// What an initiate frame carries: the value itself, or the announcement of a segmented transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Initiate {
    Expedited(Expedited),
    /// Segmented, with the total size in bytes when indicated.
    Segmented {
        size: Option<u32>,
    },
}

/// Client → server (0x600 + node id).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdoRequest {
    InitiateDownload {
        addr: ObjAddr,
        init: Initiate,
    },
    DownloadSegment {
        toggle: bool,
        seg: Segment,
        last: bool,
    },
    InitiateUpload {
        addr: ObjAddr,
    },
    UploadSegment {
        toggle: bool,
    },
    Abort {
        addr: ObjAddr,
        abort: SdoAbort,
    },
}

/// Server → client (0x580 + node id).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdoResponse {
    InitiateDownload {
        addr: ObjAddr,
    },
    DownloadSegment {
        toggle: bool,
    },
    InitiateUpload {
        addr: ObjAddr,
        init: Initiate,
    },
    UploadSegment {
        toggle: bool,
        seg: Segment,
        last: bool,
    },
    Abort {
        addr: ObjAddr,
        abort: SdoAbort,
    },
}

/// Why an SDO frame did not decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SdoCodecError {
    #[error("SDO frames carry 8 data bytes, got {0}")]
    Length(usize),
    #[error("unknown or unsupported SDO command specifier in byte {0:#04x}")]
    CommandSpecifier(u8),
}

fn addr_of(d: &[u8; 8]) -> ObjAddr {
    ObjAddr::new(u16::from_le_bytes([d[1], d[2]]), d[3])
}

fn put_addr(d: &mut [u8; 8], addr: ObjAddr) {
    let i = addr.index.to_le_bytes();
    d[1] = i[0];
    d[2] = i[1];
    d[3] = addr.sub;
}

/// Command byte and bytes 4..8 of an initiate frame (same layout for download request and upload response).
fn encode_initiate(d: &mut [u8; 8], specifier: u8, init: &Initiate) {
    match init {
        Initiate::Expedited(e) => {
            d[0] = if e.size_indicated {
                let n = 4 - e.len; // number of bytes that do NOT contain data
                specifier << 5 | (n & 3) << 2 | 0b11
            } else {
                specifier << 5 | 0b10
            };
            d[4..8].copy_from_slice(&e.bytes);
        }
        Initiate::Segmented { size: Some(s) } => {
            d[0] = specifier << 5 | 0b01;
            d[4..8].copy_from_slice(&s.to_le_bytes());
        }
        Initiate::Segmented { size: None } => d[0] = specifier << 5,
    }
}

fn decode_initiate(d: &[u8; 8]) -> Initiate {
    let expedited = d[0] & 0b10 != 0;
    let size_indicated = d[0] & 0b01 != 0;
    if expedited {
        let len = if size_indicated {
            4 - ((d[0] >> 2) & 3)
        } else {
            // Size not indicated: CiA 301 leaves the length unspecified; carry all 4 bytes.
            4
        };
        Initiate::Expedited(Expedited {
            bytes: [d[4], d[5], d[6], d[7]],
            len,
            size_indicated,
        })
    } else if size_indicated {
        Initiate::Segmented {
            size: Some(u32::from_le_bytes([d[4], d[5], d[6], d[7]])),
        }
    } else {
        Initiate::Segmented { size: None }
    }
}

/// Command byte and payload of a segment frame (same layout for download request and upload response).
fn encode_segment(d: &mut [u8; 8], specifier: u8, toggle: bool, seg: &Segment, last: bool) {
    let n = 7 - seg.len; // bytes that do NOT contain data
    d[0] = specifier << 5 | u8::from(toggle) << 4 | (n & 7) << 1 | u8::from(last);
    d[1..8].copy_from_slice(&seg.bytes);
}

fn decode_segment(d: &[u8; 8]) -> (bool, Segment, bool) {
    let toggle = d[0] & 0x10 != 0;
    let n = (d[0] >> 1) & 7;
    let last = d[0] & 1 != 0;
    let mut bytes = [0; 7];
    bytes.copy_from_slice(&d[1..8]);
    (toggle, Segment { bytes, len: 7 - n }, last)
}

fn encode_abort(d: &mut [u8; 8], addr: ObjAddr, abort: SdoAbort) {
    d[0] = 0x80;
    put_addr(d, addr);
    d[4..8].copy_from_slice(&abort.code().to_le_bytes());
}

fn abort_of(d: &[u8; 8]) -> SdoAbort {
    SdoAbort::from_code(u32::from_le_bytes([d[4], d[5], d[6], d[7]]))
}

fn eight(data: &[u8]) -> Result<[u8; 8], SdoCodecError> {
    <[u8; 8]>::try_from(data).map_err(|_| SdoCodecError::Length(data.len()))
}

impl SdoRequest {
    pub fn to_bytes(&self) -> [u8; 8] {
        let mut d = [0u8; 8];
        match self {
            Self::InitiateDownload { addr, init } => {
                encode_initiate(&mut d, 1, init);
                put_addr(&mut d, *addr);
            }
            Self::DownloadSegment { toggle, seg, last } => {
                encode_segment(&mut d, 0, *toggle, seg, *last)
            }
            Self::InitiateUpload { addr } => {
                d[0] = 2 << 5;
                put_addr(&mut d, *addr);
            }
            Self::UploadSegment { toggle } => d[0] = 3 << 5 | u8::from(*toggle) << 4,
            Self::Abort { addr, abort } => encode_abort(&mut d, *addr, *abort),
        }
        d
    }

    pub fn from_bytes(data: &[u8]) -> Result<Self, SdoCodecError> {
        let d = eight(data)?;
        Ok(match d[0] >> 5 {
            0 => {
                let (toggle, seg, last) = decode_segment(&d);
                Self::DownloadSegment { toggle, seg, last }
            }
            1 => Self::InitiateDownload {
                addr: addr_of(&d),
                init: decode_initiate(&d),
            },
            2 => Self::InitiateUpload { addr: addr_of(&d) },
            3 => Self::UploadSegment {
                toggle: d[0] & 0x10 != 0,
            },
            4 => Self::Abort {
                addr: addr_of(&d),
                abort: abort_of(&d),
            },
            _ => return Err(SdoCodecError::CommandSpecifier(d[0])),
        })
    }

    pub fn to_frame(&self, node: NodeId) -> CanFrame {
        std_frame(node.cob_id(cob::SDO_RX), &self.to_bytes())
    }
}

impl SdoResponse {
    pub fn to_bytes(&self) -> [u8; 8] {
        let mut d = [0u8; 8];
        match self {
            Self::InitiateDownload { addr } => {
                d[0] = 3 << 5;
                put_addr(&mut d, *addr);
            }
            Self::DownloadSegment { toggle } => d[0] = 1 << 5 | u8::from(*toggle) << 4,
            Self::InitiateUpload { addr, init } => {
                encode_initiate(&mut d, 2, init);
                put_addr(&mut d, *addr);
            }
            Self::UploadSegment { toggle, seg, last } => {
                encode_segment(&mut d, 0, *toggle, seg, *last)
            }
            Self::Abort { addr, abort } => encode_abort(&mut d, *addr, *abort),
        }
        d
    }

    pub fn from_bytes(data: &[u8]) -> Result<Self, SdoCodecError> {
        let d = eight(data)?;
        Ok(match d[0] >> 5 {
            0 => {
                let (toggle, seg, last) = decode_segment(&d);
                Self::UploadSegment { toggle, seg, last }
            }
            1 => Self::DownloadSegment {
                toggle: d[0] & 0x10 != 0,
            },
            2 => Self::InitiateUpload {
                addr: addr_of(&d),
                init: decode_initiate(&d),
            },
            3 => Self::InitiateDownload { addr: addr_of(&d) },
            4 => Self::Abort {
                addr: addr_of(&d),
                abort: abort_of(&d),
            },
            _ => return Err(SdoCodecError::CommandSpecifier(d[0])),
        })
    }

    pub fn to_frame(&self, node: NodeId) -> CanFrame {
        std_frame(node.cob_id(cob::SDO_TX), &self.to_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expedited_download_matches_cia301_bytes() {
        // Write u16 0x000A to 0x6060:00 → 2B 60 60 00 0A 00 00 00.
        let req = SdoRequest::InitiateDownload {
            addr: ObjAddr::new(0x6060, 0),
            init: Initiate::Expedited(Expedited::new(&[0x0A, 0x00]).unwrap()),
        };
        assert_eq!(req.to_bytes(), [0x2B, 0x60, 0x60, 0x00, 0x0A, 0, 0, 0]);
        // 1-byte write uses 0x2F, 4-byte 0x23.
        let one = SdoRequest::InitiateDownload {
            addr: ObjAddr::new(0x6060, 0),
            init: Initiate::Expedited(Expedited::new(&[10]).unwrap()),
        };
        assert_eq!(one.to_bytes()[0], 0x2F);
        let up = SdoRequest::InitiateUpload {
            addr: ObjAddr::new(0x1018, 1),
        };
        assert_eq!(up.to_bytes(), [0x40, 0x18, 0x10, 0x01, 0, 0, 0, 0]);
        let ack = SdoResponse::from_bytes(&[0x60, 0x60, 0x60, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            ack,
            SdoResponse::InitiateDownload {
                addr: ObjAddr::new(0x6060, 0)
            }
        );
        // Upload response with 4 bytes: 43.
        let r = SdoResponse::from_bytes(&[0x43, 0x18, 0x10, 1, 0x78, 0x56, 0x34, 0x12]).unwrap();
        match r {
            SdoResponse::InitiateUpload {
                init: Initiate::Expedited(e),
                ..
            } => assert_eq!(e.as_u32(), 0x1234_5678),
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn expedited_without_size_keeps_that_on_the_wire() {
        // 22 = initiate download, expedited, size not indicated.
        let bytes = [0x22, 0x72, 0x60, 0x00, 0x84, 0x03, 0, 0];
        let req = SdoRequest::from_bytes(&bytes).unwrap();
        let SdoRequest::InitiateDownload {
            init: Initiate::Expedited(e),
            ..
        } = req
        else {
            panic!("expedited download expected, got {req:?}");
        };
        assert!(!e.size_indicated());
        assert_eq!(e.data(), &[0x84, 0x03, 0, 0]);
        assert_eq!(req.to_bytes(), bytes);
        assert!(Expedited::new(&[1]).unwrap().size_indicated());
    }

    #[test]
    fn abort_codes_map_both_ways() {
        assert_eq!(SdoAbort::from_code(0x0602_0000), SdoAbort::NoSuchObject);
        assert_eq!(SdoAbort::NoSuchSubIndex.code(), 0x0609_0011);
        assert_eq!(SdoAbort::ReadOnly.code(), 0x0601_0002);
        assert_eq!(
            SdoAbort::from_code(0x1234_5678),
            SdoAbort::Other(0x1234_5678)
        );
        let a = SdoResponse::Abort {
            addr: ObjAddr::new(0x2000, 0),
            abort: SdoAbort::NoSuchObject,
        };
        assert_eq!(
            a.to_bytes(),
            [0x80, 0x00, 0x20, 0x00, 0x00, 0x00, 0x02, 0x06]
        );
        for (abort, code) in ABORTS {
            assert_eq!(SdoAbort::from_code(code), abort);
            assert_eq!(abort.code(), code);
        }
    }

    #[test]
    fn segment_bytes() {
        let s = SdoResponse::UploadSegment {
            toggle: true,
            seg: Segment::new(b"abc").unwrap(),
            last: true,
        };
        // t=1, n=4, c=1 → 0001 1001.
        assert_eq!(s.to_bytes()[0], 0x19);
        assert_eq!(
            SdoRequest::from_bytes(&[0xC0, 0, 0, 0, 0, 0, 0, 0]),
            Err(SdoCodecError::CommandSpecifier(0xC0))
        );
        assert_eq!(
            SdoRequest::from_bytes(&[0x40]),
            Err(SdoCodecError::Length(1))
        );
    }
}
