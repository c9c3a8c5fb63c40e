//! A readable summary of a parsed description (what `od-dump` prints).

use std::fmt::Write;

use crate::model::{EsiDevice, ObjectDictionary, PdoDirection, PdoMap, ValueSel};
use crate::units::torque_scale;

fn hex(v: Option<u32>) -> String {
    v.map_or_else(|| "-".to_owned(), |v| format!("0x{v:08X}"))
}

fn identity(out: &mut String, od: &ObjectDictionary) {
    let id = &od.identity;
    let _ = writeln!(
        out,
        "identity: vendor {} ({}), product {} ({}), revision {}, serial {}",
        hex(id.vendor_id),
        id.vendor_name.as_deref().unwrap_or("-"),
        hex(id.product_code),
        id.product_name.as_deref().unwrap_or("-"),
        hex(id.revision),
        hex(id.serial),
    );
    let _ = writeln!(out, "objects: {}", od.objects.len());
}

fn modes_and_torque(out: &mut String, od: &ObjectDictionary, sel: ValueSel) {
    match od.supported_modes(sel) {
        Some(m) => {
            let names: Vec<&str> = m.modes().iter().map(|m| m.abbreviation()).collect();
            let _ = writeln!(
                out,
                "0x6502: 0x{:X} = {} (vendor bits 0x{:X})",
                m.0,
                names.join(" "),
                m.vendor_bits()
            );
        }
        None => {
            let _ = writeln!(out, "0x6502: no value in the description");
        }
    }
    let t = torque_scale(od, sel);
    match t.nm_per_unit() {
        Some(n) => {
            let _ = writeln!(
                out,
                "torque: {n:.9} Nm per unit of 0x6071/0x6077 ({})",
                t.source
            );
        }
        None => {
            let _ = writeln!(out, "torque: {}", t.source);
        }
    }
    if let Some(i) = t.rated_current_ma {
        let _ = writeln!(out, "  0x6075 rated current: {i} mA");
    }
}

fn pdo(out: &mut String, p: &PdoMap) {
    let dir = match p.direction {
        PdoDirection::Rx => "Rx",
        PdoDirection::Tx => "Tx",
    };
    let _ = write!(
        out,
        "  {dir} 0x{:04X} {} ({} bytes{}{})",
        p.index,
        p.name,
        p.byte_len(),
        if p.fixed { ", fixed" } else { "" },
        p.sm.map_or_else(String::new, |s| format!(", SM{s}")),
    );
    if let Some(c) = &p.comm {
        let _ = write!(
            out,
            " cob-id {:?} type {:?}{}",
            c.cob_id,
            c.transmission_type,
            if c.disabled() == Some(true) {
                " disabled"
            } else {
                ""
            }
        );
    }
    let _ = writeln!(out);
    for e in &p.entries {
        let _ = writeln!(
            out,
            "    @{:>4} bit  0x{:04X}:{:02X} {:>2} bits  {}",
            e.bit_offset,
            e.index,
            e.sub,
            e.bit_len,
            e.name.as_deref().unwrap_or("")
        );
    }
}

/// A CANopen dictionary with its PDOs (defaults, and the commissioned ones of a DCF).
pub fn render_canopen(od: &ObjectDictionary, file: &str) -> String {
    let mut out = String::new();
    identity(&mut out, od);
    let dcf = od.is_commissioned();
    let sel = if dcf {
        ValueSel::Commissioned
    } else {
        ValueSel::Default
    };
    modes_and_torque(&mut out, od, sel);
    for (label, sel) in [
        ("default", ValueSel::Default),
        ("commissioned", ValueSel::Commissioned),
    ] {
        if label == "commissioned" && !dcf {
            continue;
        }
        let _ = writeln!(out, "PDOs ({label}):");
        match od.canopen_pdos(sel, file) {
            Ok(ps) => ps
                .iter()
                .filter(|p| !p.entries.is_empty())
                .for_each(|p| pdo(&mut out, p)),
            Err(e) => {
                let _ = writeln!(out, "  {e}");
            }
        }
    }
    out
}

pub fn render_esi(d: &EsiDevice) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "device: {}", d.type_name);
    identity(&mut out, &d.od);
    modes_and_torque(&mut out, &d.od, ValueSel::Default);
    if let Some(c) = d.mailbox.coe {
        let _ = writeln!(
            out,
            "CoE: {c:?}; EoE {} FoE {}",
            d.mailbox.eoe, d.mailbox.foe
        );
    }
    for sm in &d.sync_managers {
        let _ = writeln!(
            out,
            "Sm {} start {:?} control {:?} watchdog {:?}",
            sm.kind,
            sm.start_address,
            sm.control_byte,
            sm.watchdog()
        );
    }
    for m in &d.dc_op_modes {
        let _ = writeln!(
            out,
            "Dc {} AssignActivate 0x{:04X} sync0 {:?} shift {:?}",
            m.name, m.assign_activate, m.cycle_time_sync0, m.shift_time_sync0
        );
    }
    if let Some(t) = d.min_cycle_time_ns() {
        let _ = writeln!(out, "0x1C32:05 minimum cycle time: {t} ns");
    }
    // The plan's own writes (mode and interpolation period) override a vendor's InitCmds.
    for (c, fate) in d.init_cmd_plan(&[(0x6060, 0), (0x60C2, 1), (0x60C2, 2)]) {
        let _ = writeln!(
            out,
            "InitCmd {:?} 0x{:04X}:{:02X} := {:?} ({}): {fate:?}",
            c.transitions,
            c.index,
            c.sub,
            c.value_le(),
            c.comment.as_deref().unwrap_or("")
        );
    }
    for dir in [PdoDirection::Rx, PdoDirection::Tx] {
        let a = d.default_assignment(dir);
        let _ = writeln!(
            out,
            "{dir:?} default assignment: {:04X?} from {:?}; disagreeing: {:04X?}",
            a.pdos, a.source, a.disagreeing
        );
    }
    let _ = writeln!(out, "PDOs:");
    d.rx_pdos
        .iter()
        .chain(&d.tx_pdos)
        .for_each(|p| pdo(&mut out, p));
    out
}
