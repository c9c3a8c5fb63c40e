//! CiA 306 EDS and DCF reader. A DCF is an EDS of one commissioned node: `ParameterValue` holds that
//! node's set-up, `DefaultValue` the device's default; both are kept ([`crate::SubObject`]).

mod ini;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use crate::error::{Error, Location, Result};
use crate::model::{
    Access, Commissioning, DataType, FileInfo, Identity, Object, ObjectDictionary, ObjectKind,
    PdoMapping, SubObject, Value, ValueSel, parse_eds_value, parse_uint,
};
use ini::{Entry, Ini, Section};

/// Reads an EDS or DCF file (UTF-8 with or without BOM, or Latin-1; LF or CRLF).
pub fn read(path: &Path) -> Result<ObjectDictionary> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        file: file.clone(),
        source,
    })?;
    parse(&crate::text::decode(&bytes, false), &file)
}

/// Reads EDS/DCF bytes; `file` names the source in errors.
pub fn parse_bytes(bytes: &[u8], file: &str) -> Result<ObjectDictionary> {
    parse(&crate::text::decode(bytes, false), file)
}

/// What a section name is.
enum SectionName {
    Object(u16),
    Sub(u16, u8),
    /// CompactSubObj names (`[1003Name]`) and values (`[1003Value]`).
    CompactNames(u16),
    CompactValues(u16),
    Other,
}

fn classify(name: &str) -> SectionName {
    let hex4 = |s: &str| {
        (s.len() == 4)
            .then(|| u16::from_str_radix(s, 16).ok())
            .flatten()
    };
    if let Some(i) = hex4(name) {
        return SectionName::Object(i);
    }
    if name.len() > 4 && name.is_char_boundary(4) {
        let (head, tail) = name.split_at(4);
        if let Some(i) = hex4(head) {
            let t = tail.to_ascii_lowercase();
            if let Some(s) = t.strip_prefix("sub") {
                if let Ok(s) = u8::from_str_radix(s, 16) {
                    return SectionName::Sub(i, s);
                }
            } else if t == "name" {
                return SectionName::CompactNames(i);
            } else if t == "value" {
                return SectionName::CompactValues(i);
            }
        }
    }
    SectionName::Other
}

struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn at(&self, sec: &Section, e: Option<&Entry>) -> Location {
        match e {
            Some(e) => Location::Line {
                line: e.line,
                context: format!("[{}] {}", sec.name, e.key),
            },
            None => Location::Line {
                line: sec.line,
                context: format!("[{}]", sec.name),
            },
        }
    }

    fn required<'s>(&self, sec: &'s Section, key: &str) -> Result<&'s Entry> {
        sec.get(key).ok_or_else(|| {
            Error::parse(
                self.file,
                self.at(sec, None),
                format!("a `{key}=` entry"),
                "none",
            )
        })
    }

    fn uint(&self, sec: &Section, key: &str) -> Result<Option<u64>> {
        match sec.get(key) {
            None => Ok(None),
            Some(e) if e.value.is_empty() => Ok(None),
            Some(e) => parse_uint(&e.value).map(Some).ok_or_else(|| {
                Error::parse(
                    self.file,
                    self.at(sec, Some(e)),
                    "an unsigned integer",
                    e.value.as_str(),
                )
            }),
        }
    }

    fn num<T: TryFrom<u64>>(&self, sec: &Section, key: &str) -> Result<Option<T>> {
        match self.uint(sec, key)? {
            None => Ok(None),
            Some(v) => T::try_from(v).map(Some).map_err(|_| {
                let e = sec.get(key);
                Error::parse(
                    self.file,
                    self.at(sec, e),
                    format!("a number of at most {} bits", std::mem::size_of::<T>() * 8),
                    v.to_string(),
                )
            }),
        }
    }

    fn flag(&self, sec: &Section, key: &str) -> Result<Option<bool>> {
        let Some(e) = sec.get(key) else {
            return Ok(None);
        };
        // Written as 0/1, 0x0/0x1 or true/false by different tools.
        match e.value.to_ascii_lowercase().as_str() {
            "" => Ok(None),
            "false" => Ok(Some(false)),
            "true" => Ok(Some(true)),
            v => match parse_uint(v) {
                Some(0) => Ok(Some(false)),
                Some(1) => Ok(Some(true)),
                _ => Err(Error::parse(
                    self.file,
                    self.at(sec, Some(e)),
                    "0 or 1",
                    e.value.as_str(),
                )),
            },
        }
    }

    fn text(sec: &Section, key: &str) -> Option<String> {
        sec.get(key)
            .map(|e| e.value.clone())
            .filter(|v| !v.is_empty())
    }

    fn value(&self, sec: &Section, key: &str, dt: DataType) -> Result<Option<Value>> {
        match sec.get(key) {
            None => Ok(None),
            Some(e) if e.value.is_empty() => Ok(None),
            Some(e) => parse_eds_value(&e.value, dt).map(Some).map_err(|exp| {
                Error::parse(self.file, self.at(sec, Some(e)), exp, e.value.as_str())
            }),
        }
    }

    fn access(&self, sec: &Section) -> Result<Access> {
        let e = self.required(sec, "AccessType")?;
        Access::parse(&e.value).ok_or_else(|| {
            Error::parse(
                self.file,
                self.at(sec, Some(e)),
                "ro, wo, rw, rwr, rww or const",
                e.value.as_str(),
            )
        })
    }

    fn data_type(&self, sec: &Section) -> Result<DataType> {
        let e = self.required(sec, "DataType")?;
        let code = parse_uint(&e.value)
            .and_then(|c| u16::try_from(c).ok())
            .ok_or_else(|| {
                Error::parse(
                    self.file,
                    self.at(sec, Some(e)),
                    "a data type code such as 0x0007",
                    e.value.as_str(),
                )
            })?;
        Ok(DataType::from_code(code))
    }

    /// A VAR's or sub-index's attributes from its section.
    fn sub(&self, sec: &Section, name: String) -> Result<SubObject> {
        let dt = self.data_type(sec)?;
        let mut s = SubObject::new(name, dt, self.access(sec)?);
        s.default = self.value(sec, "DefaultValue", dt)?;
        s.parameter = self.value(sec, "ParameterValue", dt)?;
        s.low_limit = self.value(sec, "LowLimit", dt)?;
        s.high_limit = self.value(sec, "HighLimit", dt)?;
        s.pdo_mapping = self
            .flag(sec, "PDOMapping")?
            .unwrap_or(false)
            .then_some(PdoMapping::Allowed);
        s.obj_flags = self.num(sec, "ObjFlags")?.unwrap_or(0);
        Ok(s)
    }
}

/// Reads EDS/DCF text; `file` names the source in errors.
pub fn parse(text: &str, file: &str) -> Result<ObjectDictionary> {
    let ini = Ini::parse(text, file)?;
    let cx = Ctx { file };
    let mut objects_sec: BTreeMap<u16, &Section> = BTreeMap::new();
    let mut subs: HashMap<u16, Vec<(u8, &Section)>> = HashMap::new();
    let mut compact_names: HashMap<u16, &Section> = HashMap::new();
    let mut compact_values: HashMap<u16, &Section> = HashMap::new();
    for sec in &ini.sections {
        match classify(&sec.name) {
            SectionName::Object(i) => {
                objects_sec.insert(i, sec);
            }
            SectionName::Sub(i, s) => subs.entry(i).or_default().push((s, sec)),
            SectionName::CompactNames(i) => {
                compact_names.insert(i, sec);
            }
            SectionName::CompactValues(i) => {
                compact_values.insert(i, sec);
            }
            SectionName::Other => {}
        }
    }
    if objects_sec.is_empty() && ini.section("DeviceInfo").is_none() {
        let (line, found) = ini
            .stray
            .first()
            .map_or((1, String::new()), |s| (s.line, s.text.clone()));
        return Err(Error::parse(
            file,
            Location::Line {
                line,
                context: "file".to_owned(),
            },
            "a CiA 306 file: a [DeviceInfo] or object sections",
            found,
        ));
    }
    // A stray line inside an object's sections is an error; elsewhere (vendor sections, free text
    // before the first section) it is left alone.
    for st in &ini.stray {
        let Some(sec) = st.section.and_then(|i| ini.sections.get(i)) else {
            continue;
        };
        if !matches!(classify(&sec.name), SectionName::Other) {
            return Err(Error::parse(
                file,
                Location::Line {
                    line: st.line,
                    context: format!("[{}]", sec.name),
                },
                "`key=value`, a `[section]` or a `;` comment",
                st.text.as_str(),
            ));
        }
    }
    // Every object the lists name must have its section.
    for list in ["MandatoryObjects", "OptionalObjects", "ManufacturerObjects"] {
        let Some(sec) = ini.section(list) else {
            continue;
        };
        for e in &sec.entries {
            if e.key.eq_ignore_ascii_case("SupportedObjects") {
                continue;
            }
            let idx = parse_uint(&e.value)
                .and_then(|v| u16::try_from(v).ok())
                .ok_or_else(|| {
                    Error::parse(
                        file,
                        cx.at(sec, Some(e)),
                        "an object index such as 0x1000",
                        e.value.as_str(),
                    )
                })?;
            if !objects_sec.contains_key(&idx) {
                return Err(Error::parse(
                    file,
                    cx.at(sec, Some(e)),
                    format!("a section [{idx:04X}] for the listed object"),
                    "none",
                ));
            }
        }
    }
    let mut od = ObjectDictionary::default();
    for (&index, sec) in &objects_sec {
        let obj = read_object(
            &cx,
            index,
            sec,
            subs.get(&index),
            compact_names.get(&index),
            compact_values.get(&index),
        )?;
        od.objects.insert(index, obj);
    }
    read_header(&cx, &ini, &mut od)?;
    Ok(od)
}

fn read_object(
    cx: &Ctx<'_>,
    index: u16,
    sec: &Section,
    subs: Option<&Vec<(u8, &Section)>>,
    names: Option<&&Section>,
    values: Option<&&Section>,
) -> Result<Object> {
    let name = cx.required(sec, "ParameterName")?.value.clone();
    // CiA 306: ObjectType defaults to VAR (7) where it is left out.
    let kind = ObjectKind::from_code(cx.num(sec, "ObjectType")?.unwrap_or(7));
    let mut obj = Object {
        index,
        name: name.clone(),
        kind,
        subs: BTreeMap::new(),
        obj_flags: cx.num(sec, "ObjFlags")?.unwrap_or(0),
    };
    // DEFSTRUCT (6) and other codes are read with sub-indices where the file gives them.
    let has_subs = kind.has_subs() || (matches!(kind, ObjectKind::Other(_)) && subs.is_some());
    if !has_subs {
        let mut s = if kind == ObjectKind::Domain && sec.get("DataType").is_none() {
            SubObject::new(name.clone(), DataType::Domain, Access::Rw)
        } else {
            cx.sub(sec, name.clone())?
        };
        // The object-level ObjFlags belong to the variable.
        s.obj_flags = obj.obj_flags;
        obj.subs.insert(0, s);
        return Ok(obj);
    }
    let compact: u8 = cx.num(sec, "CompactSubObj")?.unwrap_or(0);
    if compact > 0 {
        // CiA 306 §4.5.2.3: sub 0 holds the count; the entries share the object's type and access,
        // take names from [iiiiName] and defaults from [iiiiValue] (or the object's DefaultValue).
        let dt = cx.data_type(sec)?;
        let access = cx.access(sec)?;
        let mut s0 = SubObject::new("Number of entries", DataType::Unsigned8, Access::Ro);
        s0.default = Some(Value::Unsigned(u64::from(compact)));
        obj.subs.insert(0, s0);
        let common_default = cx.value(sec, "DefaultValue", dt)?;
        let mapping = cx
            .flag(sec, "PDOMapping")?
            .unwrap_or(false)
            .then_some(PdoMapping::Allowed);
        for k in 1..=compact {
            let key = k.to_string();
            let sub_name = names
                .and_then(|n| Ctx::text(n, &key))
                .unwrap_or_else(|| format!("{name}{k}"));
            let mut s = SubObject::new(sub_name, dt, access);
            s.pdo_mapping = mapping;
            s.default = match values {
                Some(v) if v.get(&key).is_some() => cx.value(v, &key, dt)?,
                _ => common_default.clone(),
            };
            obj.subs.insert(k, s);
        }
        return Ok(obj);
    }
    for (k, ssec) in subs.into_iter().flatten() {
        let sub_name = cx.required(ssec, "ParameterName")?.value.clone();
        obj.subs.insert(*k, cx.sub(ssec, sub_name)?);
    }
    Ok(obj)
}

fn read_header(cx: &Ctx<'_>, ini: &Ini, od: &mut ObjectDictionary) -> Result<()> {
    let mut id = Identity::default();
    let mut fi = FileInfo::default();
    if let Some(d) = ini.section("DeviceInfo") {
        id.vendor_id = cx.num(d, "VendorNumber")?;
        id.product_code = cx.num(d, "ProductNumber")?;
        id.revision = cx.num(d, "RevisionNumber")?;
        id.vendor_name = Ctx::text(d, "VendorName");
        id.product_name = Ctx::text(d, "ProductName");
        id.order_code = Ctx::text(d, "OrderCode");
        fi.nr_of_rx_pdo = cx.num(d, "NrOfRXPDO")?;
        fi.nr_of_tx_pdo = cx.num(d, "NrOfTXPDO")?;
        fi.lss_supported = cx.flag(d, "LSS_Supported")?;
    }
    if let Some(f) = ini.section("FileInfo") {
        fi.file_name = Ctx::text(f, "FileName");
        fi.description = Ctx::text(f, "Description");
        fi.created_by = Ctx::text(f, "CreatedBy");
        fi.modified_by = Ctx::text(f, "ModifiedBy");
    }
    // CiA 306 spells it DeviceComissioning; accept the correct spelling too.
    let com = ini
        .section("DeviceComissioning")
        .or_else(|| ini.section("DeviceCommissioning"));
    if let Some(c) = com {
        od.commissioning = Some(Commissioning {
            node_id: cx.num(c, "NodeID")?,
            node_name: Ctx::text(c, "NodeName"),
            baudrate: cx.num(c, "Baudrate")?,
            lss_serial: cx.num(c, "LSS_SerialNumber")?,
        });
    }
    // Where [DeviceInfo] leaves the identity out, 0x1018 may give it (0 there means "not set").
    let from_1018 = |sub| {
        od.uint(0x1018, sub, ValueSel::Commissioned)
            .and_then(|v| u32::try_from(v).ok())
            .filter(|v| *v != 0)
    };
    id.vendor_id = id.vendor_id.or_else(|| from_1018(1));
    id.product_code = id.product_code.or_else(|| from_1018(2));
    id.revision = id.revision.or_else(|| from_1018(3));
    id.serial = od
        .commissioning
        .as_ref()
        .and_then(|c| c.lss_serial)
        .or_else(|| from_1018(4));
    od.identity = id;
    od.file_info = fi;
    Ok(())
}
