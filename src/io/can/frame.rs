//! 1 kHz path. The CAN frame as every layer of sead sees it: a classic CAN 2.0 data frame, `Copy`, no heap.

use core::fmt;

/// Largest standard (11-bit) identifier.
pub const STD_ID_MAX: u32 = 0x7FF;
/// Largest extended (29-bit) identifier.
pub const EXT_ID_MAX: u32 = 0x1FFF_FFFF;

/// A classic CAN data frame: an identifier and 0..=8 data bytes. `Default` is the empty frame with id 0
/// (the filler of fixed-capacity frame lists).
#[derive(Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u32,
    extended: bool,
    len: u8,
    data: [u8; 8],
}

/// Why a frame could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("CAN id {id:#x} does not fit in {bits} bits")]
    IdOutOfRange { id: u32, bits: u8 },
    #[error("a classic CAN frame carries at most 8 data bytes, got {0}")]
    TooLong(usize),
}

impl CanFrame {
    /// A standard-id (11-bit) data frame.
    pub fn new(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        if id > STD_ID_MAX {
            return Err(FrameError::IdOutOfRange { id, bits: 11 });
        }
        Self::build(id, false, data)
    }

    /// An extended-id (29-bit) data frame.
    pub fn new_extended(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        if id > EXT_ID_MAX {
            return Err(FrameError::IdOutOfRange { id, bits: 29 });
        }
        Self::build(id, true, data)
    }

    /// A standard frame from an id and payload that the protocol code built itself: the id is masked to 11
    /// bits and the payload cut to 8 bytes, so it cannot fail (callers construct both within range).
    pub(crate) fn std_from_parts(id: u32, data: &[u8]) -> Self {
        let len = data.len().min(8);
        let mut buf = [0u8; 8];
        buf[..len].copy_from_slice(&data[..len]);
        Self {
            id: id & STD_ID_MAX,
            extended: false,
            len: len as u8,
            data: buf,
        }
    }

    fn build(id: u32, extended: bool, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > 8 {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            extended,
            len: data.len() as u8,
            data: buf,
        })
    }

    pub fn id(&self) -> u32 {
        self.id
    }

    pub fn is_extended(&self) -> bool {
        self.extended
    }

    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn data(&self) -> &[u8] {
        &self.data[..self.len()]
    }
}

/// candump-like: `181#0102030405060708`.
impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.extended {
            write!(f, "{:08X}#", self.id)?;
        } else {
            write!(f, "{:03X}#", self.id)?;
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_ids_and_lengths() {
        assert_eq!(
            CanFrame::new(0x800, &[]),
            Err(FrameError::IdOutOfRange {
                id: 0x800,
                bits: 11
            })
        );
        assert_eq!(CanFrame::new(0x10, &[0; 9]), Err(FrameError::TooLong(9)));
        let f = CanFrame::new(0x181, &[1, 2, 3]).unwrap();
        assert_eq!((f.id(), f.data(), f.len()), (0x181, &[1u8, 2, 3][..], 3));
        assert_eq!(format!("{f}"), "181#010203");
    }
}
