use std::fmt::Write;

use crate::model::{
    Access, EsiDevice, Object, PdoMap, PdoMapping, SubObject, Value, ValueKind, encode_le,
};

fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

fn bits_of(s: &SubObject) -> u32 {
    s.bit_size.or(s.data_type.bit_size()).unwrap_or(0)
}

fn type_name(s: &SubObject) -> String {
    s.data_type.esi_name(bits_of(s) / 8)
}

fn literal(v: &Value) -> String {
    match v {
        Value::Unsigned(x) | Value::NodeIdPlus(x) => format!("#x{x:X}"),
        Value::Signed(x) => x.to_string(),
        Value::Real(x) => format!("{x:?}"),
        Value::Text(t) => esc(t),
        Value::Bytes(b) => b.iter().map(|x| format!("{x:02X}")).collect(),
    }
}

fn values(o: &mut String, s: &SubObject, pad: &str) {
    let _ = writeln!(o, "{pad}<Info>");
    if let Some(v) = &s.default {
        match (v, s.data_type.kind()) {
            (Value::Text(t), ValueKind::Text) => {
                let _ = writeln!(o, "{pad}  <DefaultString>{}</DefaultString>", esc(t));
            }
            _ => {
                if let Some(b) = encode_le(v, s.data_type, bits_of(s)) {
                    let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
                    let _ = writeln!(o, "{pad}  <DefaultData>{hex}</DefaultData>");
                }
            }
        }
    }
    if let Some(v) = &s.low_limit {
        let _ = writeln!(o, "{pad}  <MinValue>{}</MinValue>", literal(v));
    }
    if let Some(v) = &s.high_limit {
        let _ = writeln!(o, "{pad}  <MaxValue>{}</MaxValue>", literal(v));
    }
    if let Some(u) = s.unit {
        let _ = writeln!(o, "{pad}  <Unit>#x{u:08X}</Unit>");
    }
    let _ = writeln!(o, "{pad}</Info>");
}

fn flags(o: &mut String, access: Access, pdo: Option<PdoMapping>, pad: &str) {
    let _ = writeln!(
        o,
        "{pad}<Flags>\n{pad}  <Access>{}</Access>",
        access.as_str()
    );
    let m = match pdo {
        None => None,
        Some(PdoMapping::Rx) => Some("R"),
        Some(PdoMapping::Tx) => Some("T"),
        Some(PdoMapping::RxTx | PdoMapping::Allowed) => Some("RT"),
    };
    if let Some(m) = m {
        let _ = writeln!(o, "{pad}  <PdoMapping>{m}</PdoMapping>");
    }
    let _ = writeln!(o, "{pad}</Flags>");
}

fn record_type(o: &mut String, obj: &Object) {
    let _ = writeln!(
        o,
        "          <DataType>\n            <Name>DT{:04X}</Name>",
        obj.index
    );
    let total: u32 = obj.subs.values().map(bits_of).sum();
    let _ = writeln!(o, "            <BitSize>{total}</BitSize>");
    let mut offs = 0;
    for (k, s) in &obj.subs {
        let _ = writeln!(
            o,
            "            <SubItem>\n              <SubIdx>{k}</SubIdx>\n              <Name>{}</Name>\n              <Type>{}</Type>\n              <BitSize>{}</BitSize>\n              <BitOffs>{offs}</BitOffs>",
            esc(&s.name),
            esc(&type_name(s)),
            bits_of(s)
        );
        flags(o, s.access, s.pdo_mapping, "              ");
        let _ = writeln!(o, "            </SubItem>");
        offs += bits_of(s);
    }
    let _ = writeln!(o, "          </DataType>");
}

fn object(o: &mut String, obj: &Object) {
    let _ = writeln!(
        o,
        "          <Object>\n            <Index>#x{:04X}</Index>\n            <Name>{}</Name>",
        obj.index,
        esc(&obj.name)
    );
    if obj.kind.has_subs() {
        let total: u32 = obj.subs.values().map(bits_of).sum();
        let _ = writeln!(
            o,
            "            <Type>DT{:04X}</Type>\n            <BitSize>{total}</BitSize>\n            <Info>",
            obj.index
        );
        for s in obj.subs.values() {
            let _ = writeln!(
                o,
                "              <SubItem>\n                <Name>{}</Name>",
                esc(&s.name)
            );
            values(o, s, "                ");
            let _ = writeln!(o, "              </SubItem>");
        }
        let _ = writeln!(o, "            </Info>");
    } else if let Some(s) = obj.subs.get(&0) {
        let _ = writeln!(
            o,
            "            <Type>{}</Type>\n            <BitSize>{}</BitSize>",
            esc(&type_name(s)),
            bits_of(s)
        );
        values(o, s, "            ");
        flags(o, s.access, s.pdo_mapping, "            ");
    }
    let _ = writeln!(o, "          </Object>");
}

fn pdo(o: &mut String, p: &PdoMap, tag: &str) {
    let _ = write!(
        o,
        "      <{tag} Fixed=\"{}\" Mandatory=\"{}\"",
        u8::from(p.fixed),
        u8::from(p.mandatory)
    );
    if let Some(sm) = p.sm {
        let _ = write!(o, " Sm=\"{sm}\"");
    }
    let _ = writeln!(o, ">\n        <Index>#x{:04X}</Index>", p.index);
    if !p.name.is_empty() {
        let _ = writeln!(o, "        <Name>{}</Name>", esc(&p.name));
    }
    for x in &p.exclude {
        let _ = writeln!(o, "        <Exclude>#x{x:04X}</Exclude>");
    }
    for e in &p.entries {
        let _ = writeln!(
            o,
            "        <Entry>\n          <Index>#x{:X}</Index>\n          <SubIndex>{}</SubIndex>\n          <BitLen>{}</BitLen>",
            e.index, e.sub, e.bit_len
        );
        if let Some(n) = &e.name {
            let _ = writeln!(o, "          <Name>{}</Name>", esc(n));
        }
        let _ = writeln!(o, "        </Entry>");
    }
    let _ = writeln!(o, "      </{tag}>");
}

fn opt_attr(o: &mut String, name: &str, v: Option<impl std::fmt::UpperHex>) {
    if let Some(v) = v {
        let _ = write!(o, " {name}=\"#x{v:X}\"");
    }
}

fn device(o: &mut String, d: &EsiDevice) {
    let id = &d.od.identity;
    let _ = write!(o, "    <Device Physics=\"YY\">\n      <Type");
    opt_attr(o, "ProductCode", id.product_code);
    opt_attr(o, "RevisionNo", id.revision);
    let _ = writeln!(o, ">{}</Type>", esc(&d.type_name));
    if let Some(n) = &id.product_name {
        let _ = writeln!(o, "      <Name LcId=\"1033\">{}</Name>", esc(n));
    }
    o.push_str("      <Profile>\n");
    if let Some(p) = d.profile_no {
        let _ = writeln!(o, "        <ProfileNo>{p}</ProfileNo>");
    }
    o.push_str("        <Dictionary>\n          <DataTypes>\n");
    for obj in d.od.objects.values().filter(|x| x.kind.has_subs()) {
        record_type(o, obj);
    }
    o.push_str("          </DataTypes>\n          <Objects>\n");
    for obj in d.od.objects.values() {
        object(o, obj);
    }
    o.push_str("          </Objects>\n        </Dictionary>\n      </Profile>\n");
    for sm in &d.sync_managers {
        o.push_str("      <Sm");
        opt_attr(o, "StartAddress", sm.start_address);
        opt_attr(o, "ControlByte", sm.control_byte);
        opt_attr(o, "DefaultSize", sm.default_size);
        opt_attr(o, "MinSize", sm.min_size);
        opt_attr(o, "MaxSize", sm.max_size);
        if let Some(e) = sm.enable {
            let _ = write!(o, " Enable=\"{}\"", u8::from(e));
        }
        let _ = writeln!(o, ">{}</Sm>", esc(&sm.kind));
    }
    for p in &d.rx_pdos {
        pdo(o, p, "RxPdo");
    }
    for p in &d.tx_pdos {
        pdo(o, p, "TxPdo");
    }
    let mb = &d.mailbox;
    o.push_str("      <Mailbox>\n");
    if mb.eoe {
        o.push_str("        <EoE/>\n");
    }
    if let Some(c) = mb.coe {
        let _ = writeln!(
            o,
            "        <CoE SdoInfo=\"{}\" PdoAssign=\"{}\" PdoConfig=\"{}\" CompleteAccess=\"{}\" SegmentedSdo=\"{}\" PdoUpload=\"{}\">",
            c.sdo_info,
            c.pdo_assign,
            c.pdo_config,
            c.complete_access,
            c.segmented_sdo,
            c.pdo_upload
        );
        for c in &d.init_cmds {
            let ca = if c.complete_access {
                " CompleteAccess=\"1\""
            } else {
                ""
            };
            let _ = writeln!(o, "          <InitCmd{ca}>");
            for t in &c.transitions {
                let _ = writeln!(o, "            <Transition>{}</Transition>", esc(t));
            }
            let data: String = c.data.iter().map(|x| format!("{x:02X}")).collect();
            let _ = writeln!(
                o,
                "            <Index>#x{:04X}</Index>\n            <SubIndex>{}</SubIndex>\n            <Data>{data}</Data>",
                c.index, c.sub
            );
            if let Some(cm) = &c.comment {
                let _ = writeln!(o, "            <Comment>{}</Comment>", esc(cm));
            }
            let _ = writeln!(o, "          </InitCmd>");
        }
        o.push_str("        </CoE>\n");
    }
    if mb.foe {
        o.push_str("        <FoE/>\n");
    }
    if mb.soe {
        o.push_str("        <SoE/>\n");
    }
    o.push_str("      </Mailbox>\n      <Dc>\n");
    for m in &d.dc_op_modes {
        let _ = writeln!(
            o,
            "        <OpMode>\n          <Name>{}</Name>",
            esc(&m.name)
        );
        if let Some(desc) = &m.desc {
            let _ = writeln!(o, "          <Desc>{}</Desc>", esc(desc));
        }
        let _ = writeln!(
            o,
            "          <AssignActivate>#x{:04X}</AssignActivate>",
            m.assign_activate
        );
        for (tag, t) in [
            ("CycleTimeSync0", m.cycle_time_sync0),
            ("ShiftTimeSync0", m.shift_time_sync0),
            ("CycleTimeSync1", m.cycle_time_sync1),
            ("ShiftTimeSync1", m.shift_time_sync1),
        ] {
            if let Some(t) = t {
                let f = t
                    .factor
                    .map_or_else(String::new, |f| format!(" Factor=\"{f}\""));
                let _ = writeln!(o, "          <{tag}{f}>{}</{tag}>", t.value);
            }
        }
        o.push_str("        </OpMode>\n");
    }
    o.push_str("      </Dc>\n    </Device>\n");
}

/// An EtherCATInfo document with LF line ends; the vendor is the first device's.
pub fn esi_text(devices: &[EsiDevice], latin1: bool) -> String {
    let enc = if latin1 { "ISO-8859-1" } else { "UTF-8" };
    let mut o = format!(
        "<?xml version=\"1.0\" encoding=\"{enc}\"?>\n<!-- written by sead-od -->\n<EtherCATInfo Version=\"1.4\">\n  <Vendor>\n"
    );
    if let Some(id) = devices.first().map(|d| &d.od.identity) {
        if let Some(v) = id.vendor_id {
            let _ = writeln!(o, "    <Id>#x{v:08X}</Id>");
        }
        if let Some(n) = &id.vendor_name {
            let _ = writeln!(o, "    <Name>{}</Name>", esc(n));
        }
    }
    o.push_str("  </Vendor>\n  <Descriptions>\n    <Devices>\n");
    for d in devices {
        device(&mut o, d);
    }
    o.push_str("    </Devices>\n  </Descriptions>\n</EtherCATInfo>\n");
    o
}
