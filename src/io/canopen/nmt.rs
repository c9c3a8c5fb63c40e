//! 1 kHz path. NMT node control (0x000), SYNC (0x080) and heartbeat (0x700 + id) frames.

use super::{NodeId, WrongLength, cob, need_len, std_frame};
use crate::io::can::CanFrame;

/// An NMT node-control command (CiA 301 §7.2.8.3.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtCommand {
    Start,
    Stop,
    EnterPreOperational,
    ResetNode,
    ResetCommunication,
}

impl NmtCommand {
    pub fn code(self) -> u8 {
        match self {
            Self::Start => 0x01,
            Self::Stop => 0x02,
            Self::EnterPreOperational => 0x80,
            Self::ResetNode => 0x81,
            Self::ResetCommunication => 0x82,
        }
    }

    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0x01 => Self::Start,
            0x02 => Self::Stop,
            0x80 => Self::EnterPreOperational,
            0x81 => Self::ResetNode,
            0x82 => Self::ResetCommunication,
            _ => return None,
        })
    }
}

/// Which nodes an NMT command addresses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtTarget {
    All,
    Node(NodeId),
}

/// Why an NMT frame did not decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NmtError {
    #[error(transparent)]
    Length(#[from] WrongLength),
    #[error("not an NMT frame (id {0:#x})")]
    NotNmt(u32),
    #[error("unknown NMT command {0:#04x}")]
    UnknownCommand(u8),
    #[error("NMT node id {0} out of range")]
    BadNode(u8),
    #[error("unknown NMT state {0:#04x} in heartbeat")]
    UnknownState(u8),
}

pub fn encode_nmt(cmd: NmtCommand, target: NmtTarget) -> CanFrame {
    let node = match target {
        NmtTarget::All => 0,
        NmtTarget::Node(n) => n.get(),
    };
    std_frame(cob::NMT, &[cmd.code(), node])
}

pub fn decode_nmt(frame: &CanFrame) -> Result<(NmtCommand, NmtTarget), NmtError> {
    if frame.is_extended() || frame.id() != cob::NMT {
        return Err(NmtError::NotNmt(frame.id()));
    }
    need_len(frame, "NMT", 2)?;
    let d = frame.data();
    let cmd = NmtCommand::from_code(d[0]).ok_or(NmtError::UnknownCommand(d[0]))?;
    let target = match d[1] {
        0 => NmtTarget::All,
        n => NmtTarget::Node(NodeId::new(n).map_err(|_| NmtError::BadNode(n))?),
    };
    Ok((cmd, target))
}

/// The SYNC object: id 0x080, no data (the optional counter byte is not used).
pub fn encode_sync() -> CanFrame {
    std_frame(cob::SYNC, &[])
}

pub fn is_sync(frame: &CanFrame) -> bool {
    !frame.is_extended() && frame.id() == cob::SYNC && frame.len() <= 1
}

/// A node's NMT state as its heartbeat reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtState {
    BootUp,
    Stopped,
    Operational,
    PreOperational,
}

impl NmtState {
    pub fn code(self) -> u8 {
        match self {
            Self::BootUp => 0x00,
            Self::Stopped => 0x04,
            Self::Operational => 0x05,
            Self::PreOperational => 0x7F,
        }
    }

    pub fn from_code(code: u8) -> Option<Self> {
        // Bit 7 is the toggle of the legacy node guarding protocol; heartbeat sends it as 0.
        Some(match code & 0x7F {
            0x00 => Self::BootUp,
            0x04 => Self::Stopped,
            0x05 => Self::Operational,
            0x7F => Self::PreOperational,
            _ => return None,
        })
    }
}

pub fn encode_heartbeat(node: NodeId, state: NmtState) -> CanFrame {
    std_frame(node.cob_id(cob::HEARTBEAT), &[state.code()])
}

/// Decodes a heartbeat frame of `node`'s id (the caller has matched the id).
pub fn decode_heartbeat(frame: &CanFrame) -> Result<NmtState, NmtError> {
    need_len(frame, "heartbeat", 1)?;
    let b = frame.data()[0];
    NmtState::from_code(b).ok_or(NmtError::UnknownState(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nmt_frames_match_cia301_layout() {
        let n = NodeId::new(1).unwrap();
        let f = encode_nmt(NmtCommand::Start, NmtTarget::Node(n));
        assert_eq!((f.id(), f.data()), (0x000, &[0x01, 0x01][..]));
        assert_eq!(decode_nmt(&f), Ok((NmtCommand::Start, NmtTarget::Node(n))));
        let all = encode_nmt(NmtCommand::EnterPreOperational, NmtTarget::All);
        assert_eq!(all.data(), &[0x80, 0x00]);
        let bad = CanFrame::new(0x000, &[0x42, 1]).unwrap();
        assert_eq!(decode_nmt(&bad), Err(NmtError::UnknownCommand(0x42)));
        let hb = encode_heartbeat(n, NmtState::PreOperational);
        assert_eq!((hb.id(), hb.data()), (0x701, &[0x7F][..]));
        assert_eq!(decode_heartbeat(&hb), Ok(NmtState::PreOperational));
        let s = encode_sync();
        assert!(is_sync(&s) && s.is_empty() && s.id() == 0x080);
    }
}
