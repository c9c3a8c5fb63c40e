//! PDO communication and mapping records, with the bit offsets of the mapped objects.

use super::{Access, ObjectDictionary, Value, ValueSel};
use crate::error::{Error, Location};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PdoDirection {
    /// RPDO / RxPDO: master to device (SM2 on EtherCAT).
    Rx,
    /// TPDO / TxPDO: device to master (SM3).
    Tx,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PdoEntry {
    pub index: u16,
    pub sub: u8,
    pub bit_len: u16,
    /// Offset from the start of this PDO, computed from the entries before it.
    pub bit_offset: u32,
    pub name: Option<String>,
}

impl PdoEntry {
    /// Padding: ESI index 0, CiA 301 dummy objects 0x0001..0x0007.
    pub fn is_padding(&self) -> bool {
        self.index <= 0x0007
    }
}

/// CANopen PDO communication parameter (0x1400/0x1800 + n).
#[derive(Debug, Clone, PartialEq)]
pub struct PdoComm {
    /// COB-ID; a `$NODEID` expression stays one (EDS) unless the DCF names the node.
    pub cob_id: Option<Value>,
    pub transmission_type: Option<u8>,
    pub inhibit_time: Option<u16>,
    pub event_timer: Option<u16>,
}

impl PdoComm {
    /// CiA 301: bit 31 of the COB-ID set means the PDO does not exist / is not valid.
    pub fn disabled(&self) -> Option<bool> {
        // A node id (1..127) never reaches bit 31, so an unresolved expression answers too.
        match self.cob_id.as_ref()? {
            Value::Unsigned(c) | Value::NodeIdPlus(c) => Some(c & 0x8000_0000 != 0),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct PdoMap {
    pub direction: PdoDirection,
    /// The mapping object: 0x1600.. or 0x1A00..
    pub index: u16,
    pub name: String,
    /// The mapping cannot be changed (ESI `Fixed`, or a CANopen mapping whose sub 0 is read-only).
    pub fixed: bool,
    /// ESI `Mandatory`.
    pub mandatory: bool,
    /// ESI `Sm`: the sync manager this PDO is assigned to by default.
    pub sm: Option<u8>,
    /// ESI `Exclude`: PDOs that cannot be assigned together with this one.
    pub exclude: Vec<u16>,
    pub entries: Vec<PdoEntry>,
    /// CANopen only.
    pub comm: Option<PdoComm>,
}

impl PdoMap {
    pub fn bit_len(&self) -> u32 {
        self.entries.iter().map(|e| u32::from(e.bit_len)).sum()
    }

    pub fn byte_len(&self) -> u32 {
        self.bit_len().div_ceil(8)
    }

    /// The first entry mapping `index:sub`.
    pub fn entry(&self, index: u16, sub: u8) -> Option<&PdoEntry> {
        self.entries
            .iter()
            .find(|e| e.index == index && e.sub == sub)
    }

    /// The mapped objects without padding, as (index, sub).
    pub fn objects(&self) -> Vec<(u16, u8)> {
        self.entries
            .iter()
            .filter(|e| !e.is_padding())
            .map(|e| (e.index, e.sub))
            .collect()
    }
}

/// Entries with their bit offsets, from (index, sub, bit length, name) in mapping order.
pub fn layout(items: impl IntoIterator<Item = (u16, u8, u16, Option<String>)>) -> Vec<PdoEntry> {
    let mut offset = 0u32;
    items
        .into_iter()
        .map(|(index, sub, bit_len, name)| {
            let e = PdoEntry {
                index,
                sub,
                bit_len,
                bit_offset: offset,
                name,
            };
            offset = offset.saturating_add(u32::from(bit_len));
            e
        })
        .collect()
}

impl ObjectDictionary {
    /// The CANopen PDOs from the mapping objects 0x1600..0x17FF and 0x1A00..0x1BFF with their
    /// communication objects, as the device's defaults or as a DCF commissioned them. `file` names the
    /// source in errors.
    pub fn canopen_pdos(&self, sel: ValueSel, file: &str) -> Result<Vec<PdoMap>, Error> {
        let mut out = Vec::new();
        for (dir, map_base, comm_base) in [
            (PdoDirection::Rx, 0x1600u16, 0x1400u16),
            (PdoDirection::Tx, 0x1A00, 0x1800),
        ] {
            for (&index, obj) in self.objects.range(map_base..=map_base + 0x1FF) {
                let n = index - map_base;
                let count_sub = obj.subs.get(&0);
                let count = match count_sub.and_then(|s| s.value(sel)) {
                    Some(v) => v.as_u64().ok_or_else(|| {
                        Error::parse(
                            file,
                            Location::Object(format!("0x{index:04X}:00")),
                            "a number of mapped objects",
                            format!("{v:?}"),
                        )
                    })?,
                    // No count given: every sub with a non-zero value is mapped.
                    None => obj
                        .subs
                        .iter()
                        .filter(|(k, s)| {
                            **k > 0 && s.value(sel).and_then(|v| v.as_u64()).unwrap_or(0) != 0
                        })
                        .count() as u64,
                };
                let mut items = Vec::new();
                for k in 1..=count {
                    let at = || Location::Object(format!("0x{index:04X}:{k:02X}"));
                    let sub = u8::try_from(k).map_err(|_| {
                        Error::parse(file, at(), "at most 255 mapped objects", k.to_string())
                    })?;
                    let raw = obj
                        .subs
                        .get(&sub)
                        .and_then(|s| s.value(sel))
                        .and_then(|v| v.as_u64())
                        .ok_or_else(|| {
                            Error::parse(file, at(), "a mapping entry 0xIIIISSLL", "no value")
                        })?;
                    items.push((
                        (raw >> 16) as u16,
                        (raw >> 8) as u8,
                        (raw & 0xFF) as u16,
                        self.sub((raw >> 16) as u16, (raw >> 8) as u8)
                            .map(|s| s.name.clone()),
                    ));
                }
                let comm = self.object(comm_base + n).map(|_| PdoComm {
                    cob_id: self
                        .value(comm_base + n, 1, sel)
                        .map(|v| match (v, self.node_id()) {
                            (Value::NodeIdPlus(_), Some(id)) => v.resolve(id),
                            _ => v.clone(),
                        }),
                    transmission_type: self
                        .uint(comm_base + n, 2, sel)
                        .and_then(|v| u8::try_from(v).ok()),
                    inhibit_time: self
                        .uint(comm_base + n, 3, sel)
                        .and_then(|v| u16::try_from(v).ok()),
                    event_timer: self
                        .uint(comm_base + n, 5, sel)
                        .and_then(|v| u16::try_from(v).ok()),
                });
                out.push(PdoMap {
                    direction: dir,
                    index,
                    name: obj.name.clone(),
                    fixed: count_sub
                        .is_some_and(|s| matches!(s.access, Access::Ro | Access::Const)),
                    mandatory: false,
                    sm: None,
                    exclude: Vec::new(),
                    entries: layout(items),
                    comm,
                });
            }
        }
        Ok(out)
    }
}
