//! The EtherCAT part of a device description (ESI): sync managers, DC op modes, mailbox flags, InitCmds
//! and the ESI's PDO lists. The object dictionary itself is the shared [`ObjectDictionary`].

use super::{ObjectDictionary, PdoDirection, PdoMap, ValueSel};

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SyncManager {
    /// The element text: `MBoxOut`, `MBoxIn`, `Outputs`, `Inputs`.
    pub kind: String,
    pub start_address: Option<u16>,
    pub control_byte: Option<u8>,
    pub default_size: Option<u16>,
    pub min_size: Option<u16>,
    pub max_size: Option<u16>,
    pub enable: Option<bool>,
}

impl SyncManager {
    /// ControlByte bit 6: the SM watchdog (ESC register 0x0804 + 8n), set for Elmo's outputs (0x64).
    pub fn watchdog(&self) -> Option<bool> {
        self.control_byte.map(|c| c & 0x40 != 0)
    }
}

/// A DC time with its ESI `Factor` attribute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DcTime {
    pub value: i64,
    pub factor: Option<i64>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DcOpMode {
    pub name: String,
    pub desc: Option<String>,
    /// Written to ESC register 0x0980 (0x0300: SYNC0 active, 0: DC off / SM-synchronous).
    pub assign_activate: u16,
    pub cycle_time_sync0: Option<DcTime>,
    pub shift_time_sync0: Option<DcTime>,
    pub cycle_time_sync1: Option<DcTime>,
    pub shift_time_sync1: Option<DcTime>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CoeFlags {
    pub sdo_info: bool,
    pub pdo_assign: bool,
    pub pdo_config: bool,
    pub complete_access: bool,
    pub segmented_sdo: bool,
    pub pdo_upload: bool,
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Mailbox {
    pub coe: Option<CoeFlags>,
    pub eoe: bool,
    pub foe: bool,
    pub soe: bool,
}

/// An ESI CoE InitCmd: an SDO the vendor's tool writes on a state transition. Parsed and shown, never
/// replayed blindly: the caller's own choices override it ([`InitCmd::overridden_by`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InitCmd {
    /// `IP`, `PS`, `SO`, ... as written.
    pub transitions: Vec<String>,
    pub index: u16,
    pub sub: u8,
    /// The bytes to write, little-endian as in the file.
    pub data: Vec<u8>,
    pub complete_access: bool,
    pub comment: Option<String>,
}

impl InitCmd {
    /// The data as a little-endian unsigned number (up to 8 bytes).
    pub fn value_le(&self) -> Option<u64> {
        (self.data.len() <= 8).then(|| {
            self.data
                .iter()
                .rev()
                .fold(0u64, |a, b| (a << 8) | u64::from(*b))
        })
    }

    /// Whether one of the caller's own writes (index, sub) targets the same object.
    pub fn overridden_by(&self, writes: &[(u16, u8)]) -> bool {
        writes
            .iter()
            .any(|&(i, s)| i == self.index && (s == self.sub || self.complete_access))
    }
}

/// What the start-up does with a vendor's InitCmd.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitCmdFate {
    /// The caller writes the same object with its own value.
    Overridden,
    /// Shown in the plan, not written.
    NotReplayed,
}

/// Where the default PDO assignment of a sync manager came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AssignmentSource {
    /// The `Sm` attributes of RxPdo/TxPdo.
    SmAttribute,
    /// The 0x1C12/0x1C13 dictionary default.
    Dictionary,
}

/// The PDOs assigned to SM2 (Rx) or SM3 (Tx) by default.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Assignment {
    pub pdos: Vec<u16>,
    pub source: AssignmentSource,
    /// The other source's list where the two disagree (Ingenia: `Sm` names 0x1600, 0x1C12 holds none).
    pub disagreeing: Option<(AssignmentSource, Vec<u16>)>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct EsiDevice {
    pub od: ObjectDictionary,
    /// The `Type` element's text (e.g. `InoSV660N`).
    pub type_name: String,
    pub profile_no: Option<u32>,
    pub rx_pdos: Vec<PdoMap>,
    pub tx_pdos: Vec<PdoMap>,
    pub sync_managers: Vec<SyncManager>,
    pub dc_op_modes: Vec<DcOpMode>,
    pub mailbox: Mailbox,
    pub init_cmds: Vec<InitCmd>,
}

impl EsiDevice {
    pub fn pdos(&self, dir: PdoDirection) -> &[PdoMap] {
        match dir {
            PdoDirection::Rx => &self.rx_pdos,
            PdoDirection::Tx => &self.tx_pdos,
        }
    }

    pub fn pdo(&self, index: u16) -> Option<&PdoMap> {
        self.rx_pdos
            .iter()
            .chain(&self.tx_pdos)
            .find(|p| p.index == index)
    }

    /// The InitCmds with what becomes of each, given the SDO writes the caller makes itself: a command on
    /// an object the caller writes is overridden (and shown as such), the rest are left to the caller to
    /// adopt or not; none is replayed here.
    pub fn init_cmd_plan(&self, own_writes: &[(u16, u8)]) -> Vec<(&InitCmd, InitCmdFate)> {
        self.init_cmds
            .iter()
            .map(|c| {
                let fate = if c.overridden_by(own_writes) {
                    InitCmdFate::Overridden
                } else {
                    InitCmdFate::NotReplayed
                };
                (c, fate)
            })
            .collect()
    }

    /// 0x1C32:05 minimum cycle time in ns, where the ESI gives it.
    pub fn min_cycle_time_ns(&self) -> Option<u64> {
        self.od.uint(0x1C32, 5, ValueSel::Default)
    }

    /// The default assignment of a direction's sync manager.
    ///
    /// Rule: with `PdoAssign` the master writes 0x1C12/0x1C13 itself, so the ESI's `Sm` attributes win
    /// (they are what the vendor's configuration tools assign; a dictionary default of 0 entries, as in
    /// Ingenia's file, is only the power-up content). Without `PdoAssign` the master cannot change the
    /// assignment, so the dictionary default (what the device holds) wins where it names any PDO.
    /// Either way a disagreement is returned for the plan to show.
    pub fn default_assignment(&self, dir: PdoDirection) -> Assignment {
        let by_sm: Vec<u16> = self
            .pdos(dir)
            .iter()
            .filter(|p| p.sm.is_some())
            .map(|p| p.index)
            .collect();
        let assign_obj = match dir {
            PdoDirection::Rx => 0x1C12,
            PdoDirection::Tx => 0x1C13,
        };
        // Without a sub-0 default (Elmo's ESI) the dictionary says nothing about the assignment.
        let by_dict: Option<Vec<u16>> = self.od.uint(assign_obj, 0, ValueSel::Default).map(|n| {
            (1..=n.min(255))
                .filter_map(|k| self.od.uint(assign_obj, k as u8, ValueSel::Default))
                .filter_map(|v| u16::try_from(v).ok())
                .filter(|v| *v != 0)
                .collect()
        });
        let can_assign = self.mailbox.coe.is_none_or(|c| c.pdo_assign);
        let (pdos, source, other) = match by_dict {
            Some(d) if !can_assign && !d.is_empty() => {
                (d, AssignmentSource::Dictionary, Some(by_sm))
            }
            d => (by_sm, AssignmentSource::SmAttribute, d),
        };
        let disagreeing = other.filter(|o| *o != pdos).map(|o| {
            let src = match source {
                AssignmentSource::SmAttribute => AssignmentSource::Dictionary,
                AssignmentSource::Dictionary => AssignmentSource::SmAttribute,
            };
            (src, o)
        });
        Assignment {
            pdos,
            source,
            disagreeing,
        }
    }
}
