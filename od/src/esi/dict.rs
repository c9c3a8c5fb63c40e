//! The ESI `Dictionary`: `DataTypes` (records and arrays by name) and `Objects` expanded into sub-indices.

use std::collections::{BTreeMap, HashMap};

use roxmltree::Node;

use super::{Cx, child, children, name_of, text};
use crate::error::Result;
use crate::model::{
    Access, DataType, Object, ObjectKind, PdoMapping, SubObject, Value, parse_esi_data,
    parse_esi_value,
};

#[derive(Debug, Clone, Copy, Default)]
struct Flags {
    access: Option<Access>,
    pdo: Option<PdoMapping>,
}

struct DtSub {
    subidx: Option<u8>,
    name: String,
    ty: String,
    bits: Option<u32>,
    flags: Flags,
}

struct DtDef {
    base: Option<String>,
    bits: Option<u32>,
    array: Option<(u32, u32)>,
    subs: Vec<DtSub>,
}

/// One expanded sub-index before the object's Info is applied.
struct Slot {
    sub: u8,
    name: String,
    dt: DataType,
    bits: Option<u32>,
    flags: Flags,
    from_array: bool,
}

fn flags(cx: &Cx<'_, '_>, n: Option<Node<'_, '_>>) -> Result<Flags> {
    let Some(n) = n else {
        return Ok(Flags::default());
    };
    let access = match child(n, "Access") {
        None => None,
        Some(a) => {
            let t = text(a);
            Some(
                Access::parse(&t)
                    .ok_or_else(|| cx.err(a, "ro, rw, wo (or rwr, rww, const)", t.as_str()))?,
            )
        }
    };
    let pdo = match child(n, "PdoMapping") {
        None => None,
        Some(p) => {
            let t = text(p).to_ascii_uppercase();
            match t.as_str() {
                "" => None,
                "R" => Some(PdoMapping::Rx),
                "T" => Some(PdoMapping::Tx),
                "RT" | "TR" => Some(PdoMapping::RxTx),
                _ => return Err(cx.err(p, "R, T or RT", t.as_str())),
            }
        }
    };
    Ok(Flags { access, pdo })
}

fn read_types(cx: &Cx<'_, '_>, dts: Node<'_, '_>) -> Result<HashMap<String, DtDef>> {
    let mut out = HashMap::new();
    for d in children(dts, "DataType") {
        let name = text(cx.required(d, "Name")?);
        let array = match child(d, "ArrayInfo") {
            None => None,
            Some(a) => Some((
                cx.opt_num(a, "LBound")?.unwrap_or(0),
                cx.num(cx.required(a, "Elements")?)?,
            )),
        };
        let mut subs = Vec::new();
        for s in children(d, "SubItem") {
            subs.push(DtSub {
                subidx: cx.opt_num(s, "SubIdx")?,
                name: child(s, "Name").map(text).unwrap_or_default(),
                ty: text(cx.required(s, "Type")?),
                bits: cx.opt_num(s, "BitSize")?,
                flags: flags(cx, child(s, "Flags"))?,
            });
        }
        out.insert(
            name,
            DtDef {
                base: child(d, "BaseType").map(text),
                bits: cx.opt_num(d, "BitSize")?,
                array,
                subs,
            },
        );
    }
    Ok(out)
}

/// The basic type a name stands for, through the file's aliases (`BaseType`).
fn basic(types: &HashMap<String, DtDef>, name: &str) -> DataType {
    let mut n = name;
    for _ in 0..8 {
        if let Some(t) = DataType::from_esi_name(n) {
            return t;
        }
        match types.get(n).and_then(|d| d.base.as_deref()) {
            Some(b) => n = b,
            None => break,
        }
    }
    DataType::Other(0)
}

pub(super) fn read_dictionary(
    cx: &Cx<'_, '_>,
    dict: Node<'_, '_>,
) -> Result<BTreeMap<u16, Object>> {
    let types = match child(dict, "DataTypes") {
        Some(d) => read_types(cx, d)?,
        None => HashMap::new(),
    };
    let mut out = BTreeMap::new();
    if let Some(objs) = child(dict, "Objects") {
        for o in children(objs, "Object") {
            let obj = read_object(cx, &types, o)?;
            out.insert(obj.index, obj);
        }
    }
    Ok(out)
}

fn array_slots(
    types: &HashMap<String, DtDef>,
    name: &str,
    start: Option<u8>,
    def: &DtDef,
    flags: Flags,
) -> Vec<Slot> {
    let (lb, n) = def.array.unwrap_or((1, 0));
    let dt = def
        .base
        .as_deref()
        .map_or(DataType::Other(0), |b| basic(types, b));
    let bits = dt.bit_size().or_else(|| def.bits.map(|b| b / n.max(1)));
    let first = start.map_or(lb, u32::from);
    (0..n.min(256))
        .filter_map(|i| first.checked_add(i).and_then(|s| u8::try_from(s).ok()))
        .map(|sub| Slot {
            sub,
            name: format!("{name} {sub}"),
            dt,
            bits,
            flags,
            from_array: true,
        })
        .collect()
}

fn read_object(cx: &Cx<'_, '_>, types: &HashMap<String, DtDef>, o: Node<'_, '_>) -> Result<Object> {
    let index: u16 = cx.num(cx.required(o, "Index")?)?;
    let name = name_of(o).unwrap_or_default();
    let ty = text(cx.required(o, "Type")?);
    let bits: Option<u32> = cx.opt_num(o, "BitSize")?;
    let oflags = flags(cx, child(o, "Flags"))?;
    let info = child(o, "Info");
    let def = types.get(&ty);
    let (kind, slots) = match def {
        Some(d) if !d.subs.is_empty() => {
            let mut slots = Vec::new();
            let mut next = 0u8;
            let mut kind = ObjectKind::Record;
            for s in &d.subs {
                let f = Flags {
                    access: s.flags.access.or(oflags.access),
                    pdo: s.flags.pdo.or(oflags.pdo),
                };
                match types.get(&s.ty).filter(|a| a.array.is_some()) {
                    Some(a) => {
                        kind = ObjectKind::Array;
                        slots.extend(array_slots(types, &s.name, s.subidx, a, f));
                    }
                    None => slots.push(Slot {
                        sub: s.subidx.unwrap_or(next),
                        name: s.name.clone(),
                        dt: basic(types, &s.ty),
                        bits: s.bits,
                        flags: f,
                        from_array: false,
                    }),
                }
                next = slots.last().map_or(0, |l| l.sub.saturating_add(1));
            }
            (kind, slots)
        }
        Some(d) if d.array.is_some() => {
            let mut slots = vec![Slot {
                sub: 0,
                name: "Number of entries".to_owned(),
                dt: DataType::Unsigned8,
                bits: Some(8),
                flags: Flags {
                    access: Some(Access::Ro),
                    pdo: None,
                },
                from_array: false,
            }];
            slots.extend(array_slots(types, &name, None, d, oflags));
            (ObjectKind::Array, slots)
        }
        _ => (
            ObjectKind::Var,
            vec![Slot {
                sub: 0,
                name: name.clone(),
                dt: basic(types, &ty),
                bits,
                flags: oflags,
                from_array: false,
            }],
        ),
    };
    let mut obj = Object {
        index,
        name: name.clone(),
        kind,
        subs: BTreeMap::new(),
        obj_flags: 0,
    };
    let infos: Vec<Node<'_, '_>> = match (kind, info) {
        (ObjectKind::Var, Some(i)) => vec![i],
        (_, Some(i)) => children(i, "SubItem").collect(),
        (_, None) => Vec::new(),
    };
    // Info SubItems are matched to the expanded sub-indices by name where a record member has that
    // name (an ESI may leave members out), else by position (array elements have neither SubIdx nor a
    // fixed name).
    let mut info_of: Vec<Option<Node<'_, '_>>> = vec![None; slots.len()];
    for (k, inf) in infos.iter().enumerate() {
        let by_name = name_of(*inf).and_then(|n| {
            slots
                .iter()
                .enumerate()
                .position(|(j, sl)| !sl.from_array && sl.name == n && info_of[j].is_none())
        });
        if let Some(j) = by_name.or(Some(k).filter(|k| *k < slots.len() && info_of[*k].is_none())) {
            info_of[j] = Some(*inf);
        }
    }
    for (slot, inf) in slots.into_iter().zip(info_of) {
        let mut s = SubObject::new(slot.name, slot.dt, slot.flags.access.unwrap_or(Access::Ro));
        s.pdo_mapping = slot.flags.pdo;
        s.bit_size = slot.bits;
        if let Some(inf) = inf {
            let values = if kind == ObjectKind::Var {
                Some(inf)
            } else {
                if let Some(n) = name_of(inf).filter(|n| slot.from_array && !n.is_empty()) {
                    s.name = n;
                }
                child(inf, "Info")
            };
            if let Some(v) = values {
                apply_values(cx, v, &mut s)?;
            }
        }
        obj.subs.insert(slot.sub, s);
    }
    Ok(obj)
}

/// DefaultData (LE hex bytes), DefaultValue (literal), DefaultString, Min/Max, Unit.
fn apply_values(cx: &Cx<'_, '_>, info: Node<'_, '_>, s: &mut SubObject) -> Result<()> {
    let dt = s.data_type;
    let lit = |name: &str, data: &str| -> Result<Option<Value>> {
        if let Some(n) = child(info, name) {
            let t = text(n);
            if t.is_empty() {
                return Ok(None);
            }
            return parse_esi_value(&t, dt)
                .map(Some)
                .map_err(|e| cx.err(n, e, t.as_str()));
        }
        if let Some(n) = child(info, data) {
            let t = text(n);
            if t.is_empty() {
                return Ok(None);
            }
            return parse_esi_data(&t, dt)
                .map(Some)
                .map_err(|e| cx.err(n, e, t.as_str()));
        }
        Ok(None)
    };
    s.default = match child(info, "DefaultString") {
        Some(n) => Some(Value::Text(text(n))),
        None => lit("DefaultValue", "DefaultData")?,
    };
    s.low_limit = lit("MinValue", "MinData")?;
    s.high_limit = lit("MaxValue", "MaxData")?;
    s.unit = cx.opt_num(info, "Unit")?;
    Ok(())
}
