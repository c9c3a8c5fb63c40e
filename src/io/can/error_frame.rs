//! 1 kHz path. Linux SocketCAN error frames (linux/can/error.h): the class bits in the id and the
//! controller-status byte, mapped to [`CanErrorKind`] and back (candump logs and the transports both carry
//! them).

use super::CanErrorKind;

/// Set in `can_id` of an error frame.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
pub const CAN_ERR_TX_TIMEOUT: u32 = 0x001;
pub const CAN_ERR_LOSTARB: u32 = 0x002;
pub const CAN_ERR_CRTL: u32 = 0x004;
pub const CAN_ERR_PROT: u32 = 0x008;
pub const CAN_ERR_TRX: u32 = 0x010;
pub const CAN_ERR_ACK: u32 = 0x020;
pub const CAN_ERR_BUSOFF: u32 = 0x040;
pub const CAN_ERR_BUSERROR: u32 = 0x080;
pub const CAN_ERR_RESTARTED: u32 = 0x100;
/// All error classes (`CAN_ERR_MASK` without the flag).
pub const CAN_ERR_CLASS_MASK: u32 = 0x1FFF_FFFF;

/// data[1] bits for `CAN_ERR_CRTL`.
const CRTL_RX_WARNING: u8 = 0x04;
const CRTL_TX_WARNING: u8 = 0x08;
const CRTL_RX_PASSIVE: u8 = 0x10;
const CRTL_TX_PASSIVE: u8 = 0x20;

/// The most severe condition an error frame reports (one frame may carry several classes).
pub fn classify(class: u32, data: &[u8]) -> CanErrorKind {
    let crtl = if class & CAN_ERR_CRTL != 0 {
        data.get(1).copied().unwrap_or(0)
    } else {
        0
    };
    if class & CAN_ERR_BUSOFF != 0 {
        CanErrorKind::BusOff
    } else if crtl & (CRTL_RX_PASSIVE | CRTL_TX_PASSIVE) != 0 {
        CanErrorKind::ErrorPassive
    } else if crtl & (CRTL_RX_WARNING | CRTL_TX_WARNING) != 0 {
        CanErrorKind::ErrorWarning
    } else if class & CAN_ERR_LOSTARB != 0 {
        CanErrorKind::LostArbitration
    } else if class & CAN_ERR_ACK != 0 {
        CanErrorKind::NoAck
    } else if class & (CAN_ERR_PROT | CAN_ERR_BUSERROR) != 0 {
        CanErrorKind::Protocol
    } else if class & CAN_ERR_RESTARTED != 0 {
        CanErrorKind::ControllerRestarted
    } else {
        CanErrorKind::Other
    }
}

/// A representative error frame (class bits, 8 data bytes) for `kind`; `classify` maps it back to `kind`.
pub fn encode(kind: CanErrorKind) -> (u32, [u8; 8]) {
    let mut d = [0u8; 8];
    let class = match kind {
        CanErrorKind::BusOff => CAN_ERR_BUSOFF,
        CanErrorKind::ErrorPassive => {
            d[1] = CRTL_RX_PASSIVE | CRTL_TX_PASSIVE;
            CAN_ERR_CRTL
        }
        CanErrorKind::ErrorWarning => {
            d[1] = CRTL_RX_WARNING | CRTL_TX_WARNING;
            CAN_ERR_CRTL
        }
        CanErrorKind::LostArbitration => CAN_ERR_LOSTARB,
        CanErrorKind::NoAck => CAN_ERR_ACK,
        CanErrorKind::Protocol => CAN_ERR_PROT,
        CanErrorKind::ControllerRestarted => CAN_ERR_RESTARTED,
        CanErrorKind::Other => CAN_ERR_TRX,
    };
    (class, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_round_trips_and_bus_off_wins() {
        for k in CanErrorKind::ALL {
            let (c, d) = encode(k);
            assert_eq!(classify(c, &d), k);
        }
        assert_eq!(
            classify(CAN_ERR_BUSOFF | CAN_ERR_CRTL, &[0, CRTL_TX_PASSIVE]),
            CanErrorKind::BusOff
        );
        assert_eq!(classify(CAN_ERR_CRTL, &[]), CanErrorKind::Other);
    }
}
