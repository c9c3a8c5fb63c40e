//! 1 kHz path (the steps run inside the cycle). The start-up sequence as data: every NMT command, SDO write
//! and read-back the master performs before the drive may be enabled, built once from its `DriveConfig`.

use crate::io::canopen::cob;
use crate::io::canopen::nmt::NmtCommand;
use crate::io::canopen::pdo::{RPDO1_MAPPING, TPDO1_MAPPING, TRANSMISSION_SYNC_EVERY};
use crate::io::canopen::sdo::ObjAddr;
use crate::io::cia402::MODE_CST;
use sead_od::index;

use super::config::{DriveConfig, FAULT_REACTION_OPTION, QUICK_STOP_OPTION, Supervision};

#[derive(Clone, Copy, Debug)]
pub(super) enum Step {
    Nmt(NmtCommand),
    Write {
        addr: ObjAddr,
        value: u32,
        len: u8,
    },
    /// Part of PDO (re)configuration only: skipped when verifying.
    PdoWrite {
        addr: ObjAddr,
        value: u32,
        len: u8,
        intermediate: bool,
    },
    Expect {
        addr: ObjAddr,
        value: u32,
        mask: u32,
    },
    DeviceType,
    /// 0x1018 sub 1 (vendor id) or 2 (product code).
    Identity(u8),
    RatedTorque,
    /// Nothing to do here for this configuration.
    Skip,
}

pub(super) const STEPS: usize = 40;
pub(super) const COB_ID_DISABLED: u32 = 0x8000_0000;
/// Bit 30 of a PDO COB-ID (RTR allowed) is the drive's business.
pub(super) const COB_ID_MASK: u32 = 0xBFFF_FFFF;
pub(super) const PROFILE_402: u32 = 402;

pub(super) fn addr(index: u16, sub: u8) -> ObjAddr {
    ObjAddr::new(index, sub)
}

/// Writes and read-backs of one supervision object, or nothing without supervision.
fn checked(
    sup: Option<&Supervision>,
    index: u16,
    sub: u8,
    len: u8,
    value: impl Fn(&Supervision) -> u32,
) -> [Step; 2] {
    match sup {
        Some(s) => {
            let v = value(s);
            let mask = if len == 4 {
                u32::MAX
            } else {
                (1u32 << (8 * u32::from(len))) - 1
            };
            [
                Step::Write {
                    addr: addr(index, sub),
                    value: v & mask,
                    len,
                },
                Step::Expect {
                    addr: addr(index, sub),
                    value: v & mask,
                    mask,
                },
            ]
        }
        None => [Step::Skip, Step::Skip],
    }
}

pub(super) fn startup_steps(cfg: &DriveConfig) -> [Step; STEPS] {
    let sup = cfg.supervision.as_ref();
    let rpdo = cfg.node.cob_id(cob::RPDO1);
    let tpdo = cfg.node.cob_id(cob::TPDO1);
    let pw = |index, sub, value, len, intermediate| Step::PdoWrite {
        addr: addr(index, sub),
        value,
        len,
        intermediate,
    };
    let t = u32::from(TRANSMISSION_SYNC_EVERY);
    // Before anything else, by SDO (PDOs do not reach a pre-operational drive): zero torque and disable
    // voltage, for a drive still enabled after a communication reset.
    let safe_off = checked(sup, index::TARGET_TORQUE, 0, 2, |_| 0);
    let disable = checked(sup, index::CONTROLWORD, 0, 2, |_| 0);
    let abort = checked(sup, index::ABORT_CONNECTION_OPTION, 0, 2, |s| {
        s.on_loss.abort_connection_code() as u16 as u32
    });
    let qs = checked(sup, index::QUICK_STOP_OPTION, 0, 2, |_| {
        QUICK_STOP_OPTION as u16 as u32
    });
    let fr = checked(sup, index::FAULT_REACTION_OPTION, 0, 2, |_| {
        FAULT_REACTION_OPTION as u16 as u32
    });
    let slope = checked(sup, index::TORQUE_SLOPE, 0, 4, |s| {
        s.torque_slope_permille_per_s
    });
    let max_t = checked(sup, index::MAX_TORQUE, 0, 2, |s| {
        u32::from(s.max_torque_permille)
    });
    let max_i = checked(sup, index::MAX_CURRENT, 0, 2, |s| {
        u32::from(s.max_current_permille)
    });
    let consumer = checked(
        sup,
        index::CONSUMER_HEARTBEAT,
        1,
        4,
        Supervision::consumer_entry,
    );
    let identity = |sub| {
        if sup.is_some() {
            Step::Identity(sub)
        } else {
            Step::Skip
        }
    };
    [
        Step::Nmt(NmtCommand::EnterPreOperational),
        safe_off[0],
        disable[0],
        Step::DeviceType,
        identity(1),
        identity(2),
        Step::Write {
            addr: addr(0x1017, 0),
            value: u32::from(cfg.heartbeat_producer_ms),
            len: 2,
        },
        pw(0x1400, 1, COB_ID_DISABLED | rpdo, 4, true),
        pw(0x1400, 2, t, 1, false),
        pw(0x1600, 0, 0, 1, true),
        pw(0x1600, 1, RPDO1_MAPPING[0].raw(), 4, false),
        pw(0x1600, 2, RPDO1_MAPPING[1].raw(), 4, false),
        pw(0x1600, 0, RPDO1_MAPPING.len() as u32, 1, false),
        pw(0x1400, 1, rpdo, 4, false),
        pw(0x1800, 1, COB_ID_DISABLED | tpdo, 4, true),
        pw(0x1800, 2, t, 1, false),
        pw(0x1A00, 0, 0, 1, true),
        pw(0x1A00, 1, TPDO1_MAPPING[0].raw(), 4, false),
        pw(0x1A00, 2, TPDO1_MAPPING[1].raw(), 4, false),
        pw(0x1A00, 3, TPDO1_MAPPING[2].raw(), 4, false),
        pw(0x1A00, 0, TPDO1_MAPPING.len() as u32, 1, false),
        pw(0x1800, 1, tpdo, 4, false),
        Step::Write {
            addr: addr(index::MODES_OF_OPERATION, 0),
            value: MODE_CST as u8 as u32,
            len: 1,
        },
        Step::Expect {
            addr: addr(index::MODES_OF_OPERATION_DISPLAY, 0),
            value: MODE_CST as u8 as u32,
            mask: 0xFF,
        },
        Step::RatedTorque,
        abort[0],
        abort[1],
        qs[0],
        qs[1],
        fr[0],
        fr[1],
        slope[0],
        slope[1],
        max_t[0],
        max_t[1],
        max_i[0],
        max_i[1],
        // Last: the drive watches the master's heartbeat (already produced) from its next one on.
        consumer[0],
        consumer[1],
        Step::Nmt(NmtCommand::Start),
    ]
}
