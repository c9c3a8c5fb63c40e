//! ETG.2000 EtherCATInfo (ESI) reader: several devices per file, pick one by its 0-based index.
//! roxmltree keeps byte positions, so each error names the element path and its line.

mod dict;

use std::path::Path;

use roxmltree::{Document, Node};

use crate::error::{Error, Location, Result};
use crate::model::{
    CoeFlags, DcOpMode, DcTime, EsiDevice, Identity, InitCmd, Mailbox, ObjectDictionary,
    PdoDirection, PdoMap, SyncManager, layout, parse_hex_bytes,
};

/// The devices of one ESI file, in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct EsiFile {
    pub devices: Vec<EsiDevice>,
}

impl EsiFile {
    /// The `n`th device (0-based), as `--device N` picks it.
    pub fn device(&self, n: usize, file: &str) -> Result<&EsiDevice> {
        self.devices.get(n).ok_or_else(|| Error::NoSuchDevice {
            file: file.to_owned(),
            requested: n,
            count: self.devices.len(),
        })
    }

    /// The device with this product code and revision.
    pub fn find(&self, product_code: u32, revision: u32) -> Option<&EsiDevice> {
        self.devices.iter().find(|d| {
            d.od.identity.product_code == Some(product_code)
                && d.od.identity.revision == Some(revision)
        })
    }
}

pub fn read(path: &Path) -> Result<EsiFile> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        file: file.clone(),
        source,
    })?;
    parse_bytes(&bytes, &file)
}

/// Reads ESI bytes (UTF-8, UTF-16 with BOM, or Latin-1 where declared or not valid UTF-8).
pub fn parse_bytes(bytes: &[u8], file: &str) -> Result<EsiFile> {
    let text = crate::text::decode(bytes, crate::text::xml_declares_latin1(bytes));
    parse(&text, file)
}

pub fn parse(text: &str, file: &str) -> Result<EsiFile> {
    let opts = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..roxmltree::ParsingOptions::default()
    };
    let doc = Document::parse_with_options(text, opts).map_err(|e| Error::Xml {
        file: file.to_owned(),
        line: e.pos().row,
        message: e.to_string(),
    })?;
    let cx = Cx { file, doc: &doc };
    let root = doc.root_element();
    if root.tag_name().name() != "EtherCATInfo" {
        return Err(cx.err(
            root,
            "an <EtherCATInfo> root element",
            root.tag_name().name(),
        ));
    }
    let vendor = child(root, "Vendor");
    let vendor_id = match vendor.and_then(|v| child(v, "Id")) {
        Some(n) => Some(cx.num::<u32>(n)?),
        None => None,
    };
    let vendor_name = vendor.and_then(|v| name_of(v));
    let mut devices = Vec::new();
    if let Some(devs) = child(root, "Descriptions").and_then(|d| child(d, "Devices")) {
        for d in children(devs, "Device") {
            let mut dev = cx.device(d)?;
            dev.od.identity.vendor_id = vendor_id;
            dev.od.identity.vendor_name.clone_from(&vendor_name);
            devices.push(dev);
        }
    }
    Ok(EsiFile { devices })
}

pub(crate) fn child<'a, 'i>(n: Node<'a, 'i>, name: &str) -> Option<Node<'a, 'i>> {
    n.children()
        .find(|c| c.is_element() && c.tag_name().name() == name)
}

pub(crate) fn children<'a, 'i: 'a>(
    n: Node<'a, 'i>,
    name: &'a str,
) -> impl Iterator<Item = Node<'a, 'i>> + 'a {
    n.children()
        .filter(move |c| c.is_element() && c.tag_name().name() == name)
}

/// An element's text (CDATA included), trimmed.
pub(crate) fn text(n: Node<'_, '_>) -> String {
    n.children()
        .filter(|c| c.is_text())
        .filter_map(|c| c.text())
        .collect::<String>()
        .trim()
        .to_owned()
}

/// The `Name` child, English (LcId 1033) where several languages are given.
pub(crate) fn name_of(n: Node<'_, '_>) -> Option<String> {
    let names: Vec<Node<'_, '_>> = children(n, "Name").collect();
    names
        .iter()
        .find(|c| c.attribute("LcId") == Some("1033"))
        .or_else(|| names.first())
        .map(|c| text(*c))
}

/// An ESI number: `#x` hex (also `0x`), else decimal, possibly negative.
pub(crate) fn esi_int(s: &str) -> Option<i128> {
    let s = s.trim();
    let (neg, body) = match s.strip_prefix('-') {
        Some(b) => (true, b),
        None => (false, s),
    };
    let v = match body
        .strip_prefix("#x")
        .or_else(|| body.strip_prefix("#X"))
        .or_else(|| body.strip_prefix("0x"))
        .or_else(|| body.strip_prefix("0X"))
    {
        Some(h) => i128::from_str_radix(h, 16).ok()?,
        None => body.parse::<i128>().ok()?,
    };
    Some(if neg { -v } else { v })
}

pub(crate) struct Cx<'a, 'i> {
    pub file: &'a str,
    pub doc: &'a Document<'i>,
}

impl<'a, 'i> Cx<'a, 'i> {
    pub fn location(&self, n: Node<'_, '_>) -> Location {
        let mut parts = Vec::new();
        for a in n.ancestors().filter(|a| a.is_element()) {
            let name = a.tag_name().name();
            let same: Vec<_> = a
                .parent()
                .map(|p| children(p, name).collect())
                .unwrap_or_default();
            if same.len() > 1 {
                let k = same.iter().position(|s| *s == a).map_or(0, |k| k + 1);
                parts.push(format!("{name}[{k}]"));
            } else {
                parts.push(name.to_owned());
            }
        }
        parts.reverse();
        Location::Element {
            path: parts.join("/"),
            line: self.doc.text_pos_at(n.range().start).row,
        }
    }

    pub fn err(
        &self,
        n: Node<'_, '_>,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Error {
        Error::parse(self.file, self.location(n), expected, found)
    }

    pub fn required<'b>(&self, n: Node<'b, 'i>, name: &str) -> Result<Node<'b, 'i>> {
        child(n, name).ok_or_else(|| self.err(n, format!("a <{name}> element"), "none"))
    }

    /// An element's text as a number of type T.
    pub fn num<T: TryFrom<i128>>(&self, n: Node<'_, '_>) -> Result<T> {
        let t = text(n);
        esi_int(&t)
            .and_then(|v| T::try_from(v).ok())
            .ok_or_else(|| {
                self.err(
                    n,
                    format!(
                        "a number (#x hex or decimal) of {} bits",
                        std::mem::size_of::<T>() * 8
                    ),
                    t,
                )
            })
    }

    pub fn opt_num<T: TryFrom<i128>>(&self, n: Node<'_, '_>, name: &str) -> Result<Option<T>> {
        child(n, name).map(|c| self.num(c)).transpose()
    }

    pub fn attr_num<T: TryFrom<i128>>(&self, n: Node<'_, '_>, attr: &str) -> Result<Option<T>> {
        match n.attribute(attr) {
            None => Ok(None),
            Some(v) => esi_int(v)
                .and_then(|v| T::try_from(v).ok())
                .map(Some)
                .ok_or_else(|| self.err(n, format!("attribute {attr} as a number"), v)),
        }
    }

    pub fn attr_bool(&self, n: Node<'_, '_>, attr: &str) -> Result<Option<bool>> {
        match n.attribute(attr) {
            None => Ok(None),
            Some(v) => match v.trim().to_ascii_lowercase().as_str() {
                "1" | "true" => Ok(Some(true)),
                "0" | "false" => Ok(Some(false)),
                _ => Err(self.err(n, format!("attribute {attr} as true, false, 1 or 0"), v)),
            },
        }
    }

    fn device(&self, d: Node<'_, '_>) -> Result<EsiDevice> {
        let ty = self.required(d, "Type")?;
        let identity = Identity {
            product_code: self.attr_num(ty, "ProductCode")?,
            revision: self.attr_num(ty, "RevisionNo")?,
            product_name: name_of(d),
            ..Identity::default()
        };
        let profile = children(d, "Profile")
            .find(|p| child(*p, "Dictionary").is_some())
            .or_else(|| child(d, "Profile"));
        let mut od = ObjectDictionary {
            identity,
            ..ObjectDictionary::default()
        };
        let mut profile_no = None;
        if let Some(p) = profile {
            let no = child(p, "ProfileNo")
                .or_else(|| child(p, "ChannelInfo").and_then(|c| child(c, "ProfileNo")));
            profile_no = no.map(|n| self.num(n)).transpose()?;
            if let Some(dict) = child(p, "Dictionary") {
                od.objects = dict::read_dictionary(self, dict)?;
            }
        }
        let mut sync_managers = Vec::new();
        for sm in children(d, "Sm") {
            sync_managers.push(SyncManager {
                kind: text(sm),
                start_address: self.attr_num(sm, "StartAddress")?,
                control_byte: self.attr_num(sm, "ControlByte")?,
                default_size: self.attr_num(sm, "DefaultSize")?,
                min_size: self.attr_num(sm, "MinSize")?,
                max_size: self.attr_num(sm, "MaxSize")?,
                enable: self.attr_bool(sm, "Enable")?,
            });
        }
        let mut rx_pdos = Vec::new();
        for p in children(d, "RxPdo") {
            rx_pdos.push(self.pdo(p, PdoDirection::Rx)?);
        }
        let mut tx_pdos = Vec::new();
        for p in children(d, "TxPdo") {
            tx_pdos.push(self.pdo(p, PdoDirection::Tx)?);
        }
        let mut mailbox = Mailbox::default();
        let mut init_cmds = Vec::new();
        if let Some(mb) = child(d, "Mailbox") {
            mailbox.eoe = child(mb, "EoE").is_some();
            mailbox.foe = child(mb, "FoE").is_some();
            mailbox.soe = child(mb, "SoE").is_some();
            if let Some(coe) = child(mb, "CoE") {
                let f = |a| self.attr_bool(coe, a).map(|v| v.unwrap_or(false));
                mailbox.coe = Some(CoeFlags {
                    sdo_info: f("SdoInfo")?,
                    pdo_assign: f("PdoAssign")?,
                    pdo_config: f("PdoConfig")?,
                    complete_access: f("CompleteAccess")?,
                    segmented_sdo: f("SegmentedSdo")?,
                    pdo_upload: f("PdoUpload")?,
                });
                for c in children(coe, "InitCmd") {
                    init_cmds.push(self.init_cmd(c)?);
                }
            }
        }
        let mut dc_op_modes = Vec::new();
        if let Some(dc) = child(d, "Dc") {
            for m in children(dc, "OpMode") {
                dc_op_modes.push(self.op_mode(m)?);
            }
        }
        Ok(EsiDevice {
            od,
            type_name: text(ty),
            profile_no,
            rx_pdos,
            tx_pdos,
            sync_managers,
            dc_op_modes,
            mailbox,
            init_cmds,
        })
    }

    fn pdo(&self, p: Node<'_, '_>, direction: PdoDirection) -> Result<PdoMap> {
        let index = self.num(self.required(p, "Index")?)?;
        let mut exclude = Vec::new();
        for e in children(p, "Exclude") {
            exclude.push(self.num(e)?);
        }
        let mut items = Vec::new();
        for e in children(p, "Entry") {
            let idx: u16 = self.num(self.required(e, "Index")?)?;
            let sub: u8 = self.opt_num(e, "SubIndex")?.unwrap_or(0);
            let bits: u16 = self.num(self.required(e, "BitLen")?)?;
            items.push((idx, sub, bits, name_of(e)));
        }
        Ok(PdoMap {
            direction,
            index,
            name: name_of(p).unwrap_or_default(),
            fixed: self.attr_bool(p, "Fixed")?.unwrap_or(false),
            mandatory: self.attr_bool(p, "Mandatory")?.unwrap_or(false),
            sm: self.attr_num(p, "Sm")?,
            exclude,
            entries: layout(items),
            comm: None,
        })
    }

    fn init_cmd(&self, c: Node<'_, '_>) -> Result<InitCmd> {
        let data_node = self.required(c, "Data")?;
        let data_text = text(data_node);
        let data = parse_hex_bytes(&data_text)
            .ok_or_else(|| self.err(data_node, "hex bytes", data_text.as_str()))?;
        Ok(InitCmd {
            transitions: children(c, "Transition").map(text).collect(),
            index: self.num(self.required(c, "Index")?)?,
            sub: self.opt_num(c, "SubIndex")?.unwrap_or(0),
            data,
            complete_access: self.attr_bool(c, "CompleteAccess")?.unwrap_or(false),
            comment: child(c, "Comment").map(text).filter(|s| !s.is_empty()),
        })
    }

    fn op_mode(&self, m: Node<'_, '_>) -> Result<DcOpMode> {
        let time = |name: &str| -> Result<Option<DcTime>> {
            match child(m, name) {
                None => Ok(None),
                Some(n) => Ok(Some(DcTime {
                    value: self.num(n)?,
                    factor: self.attr_num(n, "Factor")?,
                })),
            }
        };
        Ok(DcOpMode {
            name: child(m, "Name").map(text).unwrap_or_default(),
            desc: child(m, "Desc").map(text),
            assign_activate: self.num(self.required(m, "AssignActivate")?)?,
            cycle_time_sync0: time("CycleTimeSync0")?,
            shift_time_sync0: time("ShiftTimeSync0")?,
            cycle_time_sync1: time("CycleTimeSync1")?,
            shift_time_sync1: time("ShiftTimeSync1")?,
        })
    }
}
