//! 1 kHz path. CANopen (CiA 301), sans-IO: wire codecs for NMT, SYNC, heartbeat, EMCY, SDO and the two
//! PDOs the daemon maps, and the master of one drive. The CiA 402 profile it carries is `io::cia402`'s.
//! Nothing here owns a socket or reads a clock.

pub mod emcy;
pub mod heartbeat;
pub mod master;
pub mod nmt;
pub mod pdo;
pub mod sdo;
pub mod sdo_client;

use crate::io::can::CanFrame;

/// COB-ID function codes (the upper 4 bits of an 11-bit CANopen identifier).
pub mod cob {
    pub const NMT: u32 = 0x000;
    pub const SYNC: u32 = 0x080;
    pub const EMCY: u32 = 0x080;
    pub const TPDO1: u32 = 0x180;
    pub const RPDO1: u32 = 0x200;
    pub const SDO_TX: u32 = 0x580;
    pub const SDO_RX: u32 = 0x600;
    pub const HEARTBEAT: u32 = 0x700;
}

/// A CANopen node id, 1..=127.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct NodeId(u8);

/// The node id was outside 1..=127.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("CANopen node id must be 1..=127, got {0}")]
pub struct BadNodeId(pub u8);

impl NodeId {
    pub fn new(id: u8) -> Result<Self, BadNodeId> {
        if (1..=127).contains(&id) {
            Ok(Self(id))
        } else {
            Err(BadNodeId(id))
        }
    }

    pub fn get(self) -> u8 {
        self.0
    }

    /// The COB-ID of `function` (one of [`cob`]) for this node.
    pub fn cob_id(self, function: u32) -> u32 {
        function + u32::from(self.0)
    }
}

impl Default for NodeId {
    fn default() -> Self {
        Self(1)
    }
}

/// What a received frame is, by COB-ID, for a master talking to one drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CobKind {
    Nmt,
    Sync,
    Emcy,
    Tpdo1,
    Rpdo1,
    SdoResponse,
    SdoRequest,
    Heartbeat,
    /// Not one of ours (another node, or a non-CANopen frame such as the sensor board).
    Other,
}

/// Classifies `frame` relative to `node`.
pub fn classify(frame: &CanFrame, node: NodeId) -> CobKind {
    if frame.is_extended() {
        return CobKind::Other;
    }
    let id = frame.id();
    match id {
        cob::NMT => CobKind::Nmt,
        cob::SYNC => CobKind::Sync,
        _ if id == node.cob_id(cob::EMCY) => CobKind::Emcy,
        _ if id == node.cob_id(cob::TPDO1) => CobKind::Tpdo1,
        _ if id == node.cob_id(cob::RPDO1) => CobKind::Rpdo1,
        _ if id == node.cob_id(cob::SDO_TX) => CobKind::SdoResponse,
        _ if id == node.cob_id(cob::SDO_RX) => CobKind::SdoRequest,
        _ if id == node.cob_id(cob::HEARTBEAT) => CobKind::Heartbeat,
        _ => CobKind::Other,
    }
}

/// A frame had the wrong length for its object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{what}: expected {expected} data bytes, got {got}")]
pub struct WrongLength {
    pub what: &'static str,
    pub expected: usize,
    pub got: usize,
}

pub(crate) fn need_len(
    frame: &CanFrame,
    what: &'static str,
    expected: usize,
) -> Result<(), WrongLength> {
    if frame.len() == expected {
        Ok(())
    } else {
        Err(WrongLength {
            what,
            expected,
            got: frame.len(),
        })
    }
}

pub(crate) fn std_frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::std_from_parts(id, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_ids_and_classification() {
        assert_eq!(NodeId::new(0), Err(BadNodeId(0)));
        assert_eq!(NodeId::new(128), Err(BadNodeId(128)));
        let n = NodeId::new(5).unwrap();
        assert_eq!(n.cob_id(cob::TPDO1), 0x185);
        let f = CanFrame::new(0x585, &[0; 8]).unwrap();
        assert_eq!(classify(&f, n), CobKind::SdoResponse);
        assert_eq!(classify(&f, NodeId::default()), CobKind::Other);
        let hb = CanFrame::new(0x705, &[5]).unwrap();
        assert_eq!(classify(&hb, n), CobKind::Heartbeat);
        let ext = CanFrame::new_extended(0x185, &[]).unwrap();
        assert_eq!(classify(&ext, n), CobKind::Other);
    }
}
