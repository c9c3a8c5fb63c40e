use std::fmt::Write;

use crate::model::{ObjectDictionary, SubObject, Value, format_eds_value};

fn kv(out: &mut String, key: &str, v: Option<impl std::fmt::Display>) {
    if let Some(v) = v {
        let _ = writeln!(out, "{key}={v}");
    }
}

fn hex(v: Option<impl std::fmt::UpperHex>) -> Option<String> {
    v.map(|v| format!("0x{v:X}"))
}

fn val(v: &Option<Value>) -> Option<String> {
    v.as_ref().map(format_eds_value)
}

fn sub_body(out: &mut String, s: &SubObject) {
    let _ = writeln!(out, "ObjectType=0x7");
    let code = s.data_type.code().unwrap_or(0);
    let _ = writeln!(out, "DataType=0x{code:04X}");
    let _ = writeln!(out, "AccessType={}", s.access.as_str());
    kv(out, "DefaultValue", val(&s.default));
    kv(out, "ParameterValue", val(&s.parameter));
    kv(out, "LowLimit", val(&s.low_limit));
    kv(out, "HighLimit", val(&s.high_limit));
    let _ = writeln!(out, "PDOMapping={}", u8::from(s.pdo_mappable()));
}

/// The dictionary as CiA 306 text with LF line ends.
pub fn eds_text(od: &ObjectDictionary) -> String {
    let mut o = String::new();
    let fi = &od.file_info;
    o.push_str("; written by sead-od\n[FileInfo]\n");
    kv(&mut o, "FileName", fi.file_name.as_deref());
    kv(&mut o, "Description", fi.description.as_deref());
    kv(&mut o, "CreatedBy", fi.created_by.as_deref());
    kv(&mut o, "ModifiedBy", fi.modified_by.as_deref());
    o.push_str("EDSVersion=4.0\n\n[DeviceInfo]\n");
    let id = &od.identity;
    kv(&mut o, "VendorName", id.vendor_name.as_deref());
    kv(&mut o, "VendorNumber", hex(id.vendor_id));
    kv(&mut o, "ProductName", id.product_name.as_deref());
    kv(&mut o, "ProductNumber", hex(id.product_code));
    kv(&mut o, "RevisionNumber", hex(id.revision));
    kv(&mut o, "OrderCode", id.order_code.as_deref());
    kv(&mut o, "NrOfRXPDO", fi.nr_of_rx_pdo);
    kv(&mut o, "NrOfTXPDO", fi.nr_of_tx_pdo);
    kv(&mut o, "LSS_Supported", fi.lss_supported.map(u8::from));
    if let Some(c) = &od.commissioning {
        o.push_str("\n[DeviceComissioning]\n");
        kv(&mut o, "NodeID", c.node_id);
        kv(&mut o, "NodeName", c.node_name.as_deref());
        kv(&mut o, "Baudrate", c.baudrate);
        kv(&mut o, "LSS_SerialNumber", hex(c.lss_serial));
    }
    let mandatory: Vec<u16> = od
        .objects
        .keys()
        .copied()
        .filter(|i| [0x1000, 0x1001, 0x1018].contains(i))
        .collect();
    let manufacturer: Vec<u16> = od
        .objects
        .keys()
        .copied()
        .filter(|i| (0x2000..0x6000).contains(i))
        .collect();
    let optional: Vec<u16> = od
        .objects
        .keys()
        .copied()
        .filter(|i| !mandatory.contains(i) && !manufacturer.contains(i))
        .collect();
    for (name, list) in [
        ("MandatoryObjects", &mandatory),
        ("OptionalObjects", &optional),
        ("ManufacturerObjects", &manufacturer),
    ] {
        let _ = writeln!(o, "\n[{name}]\nSupportedObjects={}", list.len());
        for (k, i) in list.iter().enumerate() {
            let _ = writeln!(o, "{}=0x{i:04X}", k + 1);
        }
    }
    for (index, obj) in &od.objects {
        let _ = writeln!(o, "\n[{index:04X}]\nParameterName={}", obj.name);
        if obj.kind.has_subs() {
            let _ = writeln!(o, "ObjectType=0x{:X}", obj.kind.code());
            let _ = writeln!(o, "SubNumber={}", obj.subs.len());
            let _ = writeln!(o, "ObjFlags=0x{:X}", obj.obj_flags);
            for (k, s) in &obj.subs {
                let _ = writeln!(o, "\n[{index:04X}sub{k:X}]\nParameterName={}", s.name);
                sub_body(&mut o, s);
                let _ = writeln!(o, "ObjFlags=0x{:X}", s.obj_flags);
            }
        } else if let Some(s) = obj.subs.get(&0) {
            // A VAR: its attributes stand in the object's own section; ObjFlags are the object's.
            let mut body = String::new();
            sub_body(&mut body, s);
            let body = body.replacen(
                "ObjectType=0x7",
                &format!("ObjectType=0x{:X}", obj.kind.code()),
                1,
            );
            o.push_str(&body);
            let _ = writeln!(o, "ObjFlags=0x{:X}", obj.obj_flags);
        }
    }
    o
}
