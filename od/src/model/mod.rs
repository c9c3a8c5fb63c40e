//! The object-dictionary model shared by the CANopen master, the EtherCAT start-up, the simulator and
//! the SDO tools. Architecture invariant: no I/O and no file syntax here; readers and writers convert.

mod datatype;
mod ethercat;
mod modes;
mod pdo;
mod value;

use std::collections::BTreeMap;

pub use datatype::{DataType, ValueKind};
pub use ethercat::{
    Assignment, AssignmentSource, CoeFlags, DcOpMode, DcTime, EsiDevice, InitCmd, InitCmdFate,
    Mailbox, SyncManager,
};
pub use modes::{Mode, SupportedModes};
pub use pdo::{PdoComm, PdoDirection, PdoEntry, PdoMap, layout};
pub use value::{
    Value, decode_le, encode_le, format_eds_value, parse_eds_value, parse_esi_data,
    parse_esi_value, parse_hex_bytes, parse_uint,
};

/// CiA 306 access types; ESI's ro/rw/wo map onto the first three.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Access {
    Ro,
    Wo,
    Rw,
    /// Read/write, mappable to a TPDO (process input).
    Rwr,
    /// Read/write, mappable to an RPDO (process output).
    Rww,
    Const,
}

impl Access {
    pub fn parse(s: &str) -> Option<Access> {
        Some(match s.trim().to_ascii_lowercase().as_str() {
            "ro" => Access::Ro,
            "wo" => Access::Wo,
            "rw" => Access::Rw,
            "rwr" => Access::Rwr,
            "rww" => Access::Rww,
            "const" => Access::Const,
            _ => return None,
        })
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Access::Ro => "ro",
            Access::Wo => "wo",
            Access::Rw => "rw",
            Access::Rwr => "rwr",
            Access::Rww => "rww",
            Access::Const => "const",
        }
    }

    pub fn writable(self) -> bool {
        matches!(self, Access::Wo | Access::Rw | Access::Rwr | Access::Rww)
    }
}

/// Whether and where an object may be PDO-mapped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PdoMapping {
    /// CiA 306 `PDOMapping=1`: mappable, direction by access type.
    Allowed,
    /// ESI `R`: RxPDO (outputs of the master).
    Rx,
    /// ESI `T`: TxPDO.
    Tx,
    /// ESI `RT`/`TR`.
    RxTx,
}

/// One sub-index (sub 0 of a VAR object carries the variable itself).
#[derive(Debug, Clone, PartialEq)]
pub struct SubObject {
    pub name: String,
    pub data_type: DataType,
    pub access: Access,
    pub pdo_mapping: Option<PdoMapping>,
    /// The device's default (EDS/DCF DefaultValue, ESI DefaultData/DefaultValue).
    pub default: Option<Value>,
    /// A DCF's ParameterValue: one node's commissioned set-up.
    pub parameter: Option<Value>,
    pub low_limit: Option<Value>,
    pub high_limit: Option<Value>,
    /// CiA 306 ObjFlags (bit 0: refuse write on download, bit 1: refuse read on scan).
    pub obj_flags: u32,
    /// ESI BitSize, where given.
    pub bit_size: Option<u32>,
    /// ESI unit code (CiA 303-2/ETG.1004: prefix byte, unit byte, ...), where given.
    pub unit: Option<u32>,
}

impl SubObject {
    pub fn new(name: impl Into<String>, data_type: DataType, access: Access) -> Self {
        SubObject {
            name: name.into(),
            data_type,
            access,
            pdo_mapping: None,
            default: None,
            parameter: None,
            low_limit: None,
            high_limit: None,
            obj_flags: 0,
            bit_size: None,
            unit: None,
        }
    }

    pub fn pdo_mappable(&self) -> bool {
        self.pdo_mapping.is_some()
    }

    /// The value selected: the commissioned one falls back to the default.
    pub fn value(&self, sel: ValueSel) -> Option<&Value> {
        match sel {
            ValueSel::Default => self.default.as_ref(),
            ValueSel::Commissioned => self.parameter.as_ref().or(self.default.as_ref()),
        }
    }
}

/// Which value of a DCF to read: the device's default or the node's commissioned one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueSel {
    Default,
    /// ParameterValue where given, else DefaultValue.
    Commissioned,
}

/// CiA 306 object types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    Domain,
    Var,
    Array,
    Record,
    Other(u8),
}

impl ObjectKind {
    pub fn from_code(c: u8) -> ObjectKind {
        match c {
            2 => ObjectKind::Domain,
            7 => ObjectKind::Var,
            8 => ObjectKind::Array,
            9 => ObjectKind::Record,
            o => ObjectKind::Other(o),
        }
    }

    pub fn code(self) -> u8 {
        match self {
            ObjectKind::Domain => 2,
            ObjectKind::Var => 7,
            ObjectKind::Array => 8,
            ObjectKind::Record => 9,
            ObjectKind::Other(o) => o,
        }
    }

    pub fn has_subs(self) -> bool {
        matches!(self, ObjectKind::Array | ObjectKind::Record)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    pub index: u16,
    pub name: String,
    pub kind: ObjectKind,
    /// Sub-objects by sub-index; a VAR has sub 0 only.
    pub subs: BTreeMap<u8, SubObject>,
    pub obj_flags: u32,
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Identity {
    pub vendor_id: Option<u32>,
    pub product_code: Option<u32>,
    pub revision: Option<u32>,
    pub serial: Option<u32>,
    pub vendor_name: Option<String>,
    pub product_name: Option<String>,
    pub order_code: Option<String>,
}

/// CiA 306 `[FileInfo]` and the PDO counts of `[DeviceInfo]`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FileInfo {
    pub file_name: Option<String>,
    pub description: Option<String>,
    pub created_by: Option<String>,
    pub modified_by: Option<String>,
    pub nr_of_rx_pdo: Option<u16>,
    pub nr_of_tx_pdo: Option<u16>,
    pub lss_supported: Option<bool>,
}

/// A DCF's `[DeviceComissioning]` (CiA 306 spelling).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Commissioning {
    pub node_id: Option<u8>,
    pub node_name: Option<String>,
    pub baudrate: Option<u32>,
    pub lss_serial: Option<u32>,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObjectDictionary {
    pub identity: Identity,
    pub file_info: FileInfo,
    pub commissioning: Option<Commissioning>,
    pub objects: BTreeMap<u16, Object>,
}

impl ObjectDictionary {
    pub fn object(&self, index: u16) -> Option<&Object> {
        self.objects.get(&index)
    }

    pub fn sub(&self, index: u16, sub: u8) -> Option<&SubObject> {
        self.objects.get(&index)?.subs.get(&sub)
    }

    pub fn contains(&self, index: u16) -> bool {
        self.objects.contains_key(&index)
    }

    pub fn value(&self, index: u16, sub: u8, sel: ValueSel) -> Option<&Value> {
        self.sub(index, sub)?.value(sel)
    }

    /// An integer value with `$NODEID` resolved by the DCF's node id where there is one.
    pub fn uint(&self, index: u16, sub: u8, sel: ValueSel) -> Option<u64> {
        let v = self.value(index, sub, sel)?;
        match v {
            Value::NodeIdPlus(_) => v.resolve(self.node_id()?).as_u64(),
            v => v.as_u64(),
        }
    }

    /// A DCF: a `[DeviceComissioning]` section or any ParameterValue.
    pub fn is_commissioned(&self) -> bool {
        self.commissioning.is_some()
            || self
                .objects
                .values()
                .any(|o| o.subs.values().any(|s| s.parameter.is_some()))
    }

    pub fn node_id(&self) -> Option<u8> {
        self.commissioning.as_ref()?.node_id
    }

    /// 0x6502 decoded; `None` where the object or its value is missing (e.g. Elmo's ESI gives none).
    pub fn supported_modes(&self, sel: ValueSel) -> Option<SupportedModes> {
        let raw = self.uint(0x6502, 0, sel)?;
        Some(SupportedModes(u32::try_from(raw).ok()?))
    }

    /// The dictionary with every `$NODEID` expression resolved for a node.
    pub fn resolve(&self, node_id: u8) -> ObjectDictionary {
        let mut od = self.clone();
        for obj in od.objects.values_mut() {
            for s in obj.subs.values_mut() {
                for v in [
                    &mut s.default,
                    &mut s.parameter,
                    &mut s.low_limit,
                    &mut s.high_limit,
                ]
                .into_iter()
                .flatten()
                {
                    *v = v.resolve(node_id);
                }
            }
        }
        od
    }
}
