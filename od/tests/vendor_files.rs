//! The CI step against the real vendors' files in `$SEAD_DEVICES_DIR` (`../shared/devices`, set by
//! scripts/device-tests.sh). Each file is checked against the facts of the folder's README (the fact
//! sheet), not against a snapshot of this crate's own output. Where the folder is not there, each test
//! says it did not run; the script is what refuses to pass silently.

use std::io::Write;
use std::path::PathBuf;

use sead_od::units::{NotGivenReason, TorqueScaleSource, torque_scale};
use sead_od::{
    Access, AssignmentSource, EsiDevice, Mode, ObjectDictionary, PdoDirection, PdoMap, Value,
    ValueSel, eds, esi,
};

fn devices_dir(test: &str) -> Option<PathBuf> {
    let why = match std::env::var_os("SEAD_DEVICES_DIR").map(PathBuf::from) {
        Some(d) if d.is_dir() => return Some(d),
        Some(d) => format!("SEAD_DEVICES_DIR={} is not a folder", d.display()),
        None => "SEAD_DEVICES_DIR is not set".to_owned(),
    };
    // Straight to stderr: the test harness captures println!, and this must be seen.
    let _ = writeln!(std::io::stderr(), "{test}: DID NOT RUN: {why}");
    None
}

/// CiA 402 / CiA 301 bit lengths of the objects the fact sheet names in PDOs; independent of the files.
fn cia_bits(index: u16, sub: u8) -> Option<u16> {
    Some(match (index, sub) {
        (0x6040 | 0x6041, 0) => 16,
        (0x6060 | 0x6061, 0) => 8,
        (0x6042 | 0x6044, 0) => 16,
        (0x6071 | 0x6072 | 0x6077 | 0x603F | 0x60B8 | 0x60B9 | 0x60B2 | 0x60E0 | 0x60E1, 0) => 16,
        (0x6064 | 0x607A | 0x60FF | 0x606C | 0x606B | 0x6081 | 0x6083 | 0x6084 | 0x607F, 0) => 32,
        (0x60F4 | 0x60BA | 0x60BC | 0x60FD, 0) => 32,
        (0x60FE, 1) | (0x60C1, 1) => 32,
        _ => return None,
    })
}

/// The map holds exactly these objects in this order, each at the offset the sum of the lengths before
/// it gives (lengths from CiA 402, or for vendor objects from the dictionary's data type).
fn check_map(od: &ObjectDictionary, p: &PdoMap, objects: &[(u16, u8)]) {
    // The sheet lists objects; padding entries (index 0) count for the offsets only.
    assert_eq!(p.objects(), objects, "0x{:04X}: mapped objects", p.index);
    let mut offset = 0u32;
    for e in &p.entries {
        let bits = if e.is_padding() {
            Some(e.bit_len)
        } else {
            cia_bits(e.index, e.sub)
        };
        let bits = bits.or_else(|| {
            od.sub(e.index, e.sub)?
                .data_type
                .bit_size()
                .and_then(|b| u16::try_from(b).ok())
        });
        let bits =
            bits.unwrap_or_else(|| panic!("no known length of 0x{:04X}:{:02X}", e.index, e.sub));
        assert_eq!(
            e.bit_len, bits,
            "0x{:04X}: length of 0x{:04X}:{:02X}",
            p.index, e.index, e.sub
        );
        assert_eq!(
            e.bit_offset, offset,
            "0x{:04X}: offset of 0x{:04X}:{:02X}",
            p.index, e.index, e.sub
        );
        offset += u32::from(bits);
    }
}

fn obj(list: &[u16]) -> Vec<(u16, u8)> {
    list.iter()
        .map(|&i| if i == 0x60FE { (i, 1) } else { (i, 0) })
        .collect()
}

fn pdo(ps: &[PdoMap], index: u16) -> &PdoMap {
    ps.iter()
        .find(|p| p.index == index)
        .unwrap_or_else(|| panic!("no PDO 0x{index:04X}"))
}

fn int(od: &ObjectDictionary, index: u16, sub: u8, sel: ValueSel) -> Option<i64> {
    od.value(index, sub, sel).and_then(Value::as_i64)
}

fn absent(od: &ObjectDictionary, list: &[u16]) {
    for i in list {
        assert!(!od.contains(*i), "0x{i:04X} should be absent");
    }
}

fn present(od: &ObjectDictionary, list: &[u16]) {
    for i in list {
        assert!(od.contains(*i), "0x{i:04X} should be present");
    }
}

fn modes(od: &ObjectDictionary, sel: ValueSel) -> Vec<Mode> {
    od.supported_modes(sel)
        .map(|m| m.modes())
        .unwrap_or_default()
}

use Mode::*;

#[test]
fn ros_industrial_cia402vtd_eds() {
    let Some(dir) = devices_dir("ros-industrial-cia402vtd.eds") else {
        return;
    };
    let file = dir.join("ros-industrial-cia402vtd.eds");
    let od = eds::read(&file).unwrap_or_else(|e| panic!("{e}"));
    let d = ValueSel::Default;
    assert_eq!(od.identity.vendor_id, Some(0x555));
    assert!(!od.is_commissioned(), "an EDS");
    assert_eq!(od.identity.product_name.as_deref(), Some("CIA402VTD"));
    assert_eq!(od.uint(0x1000, 0, d), Some(0xFFFF_0192));
    assert_eq!(
        (od.file_info.nr_of_rx_pdo, od.file_info.nr_of_tx_pdo),
        (Some(4), Some(4))
    );
    let ps = od
        .canopen_pdos(d, "cia402vtd")
        .unwrap_or_else(|e| panic!("{e}"));
    for (i, list) in [
        (0x1600, &[0x6040][..]),
        (0x1601, &[0x6040, 0x6060]),
        (0x1602, &[0x6040, 0x607A]),
        (0x1603, &[0x6040, 0x60FF]),
        (0x1A00, &[0x6041]),
        (0x1A01, &[0x6041, 0x6061]),
        (0x1A02, &[0x6041, 0x6064]),
        (0x1A03, &[0x6041, 0x606C]),
    ] {
        let p = pdo(&ps, i);
        check_map(&od, p, &obj(list));
        assert!(!p.fixed, "0x{i:04X} is rw");
        let comm = p.comm.as_ref().unwrap_or_else(|| panic!("0x{i:04X} comm"));
        let fourth = i == 0x1603 || i == 0x1A03;
        assert_eq!(comm.disabled(), Some(fourth), "0x{i:04X} COB-ID bit 31");
        let ty = match (p.direction, fourth) {
            (PdoDirection::Rx, false) => 0xFF,
            (PdoDirection::Rx, true) => 0xFE,
            (PdoDirection::Tx, false) => 1,
            (PdoDirection::Tx, true) => continue,
        };
        assert_eq!(
            comm.transmission_type,
            Some(ty),
            "0x{i:04X} transmission type"
        );
    }
    assert_eq!(od.supported_modes(d).map(|m| m.0), Some(0xA5));
    assert_eq!(
        modes(&od, d),
        [ProfilePosition, ProfileVelocity, Homing, CyclicSyncPosition]
    );
    absent(
        &od,
        &[
            0x6071, 0x6072, 0x6076, 0x6077, 0x6087, 0x6007, 0x603F, 0x607E,
        ],
    );
    assert_eq!(int(&od, 0x605A, 0, d), Some(2));
    let pos = od.sub(0x6064, 0).unwrap_or_else(|| panic!("0x6064"));
    assert_eq!(pos.access, Access::Ro);
    assert!(pos.pdo_mappable());
    assert_eq!(
        (int(&od, 0x1016, 0, d), int(&od, 0x1016, 1, d)),
        (Some(1), Some(0))
    );
    assert_eq!(int(&od, 0x1017, 0, d), Some(0));
    assert_eq!(
        (int(&od, 0x60C2, 1, d), int(&od, 0x60C2, 2, d)),
        (Some(1), Some(-2))
    );
    assert_eq!(
        torque_scale(&od, d).source,
        TorqueScaleSource::NotGiven(NotGivenReason::Absent)
    );
}

#[test]
fn pilz_prbt_dcf() {
    let Some(dir) = devices_dir("pilz-prbt.dcf") else {
        return;
    };
    let od = eds::read(&dir.join("pilz-prbt.dcf")).unwrap_or_else(|e| panic!("{e}"));
    let (d, c) = (ValueSel::Default, ValueSel::Commissioned);
    assert!(
        od.is_commissioned() && od.commissioning.is_none(),
        "ParameterValues, no [DeviceComissioning]"
    );
    assert!(
        od.file_info
            .created_by
            .as_deref()
            .is_some_and(|s| s.contains("Dirk Osswald") && s.contains("SCHUNK"))
    );
    assert!(
        od.file_info
            .modified_by
            .as_deref()
            .is_some_and(|s| s.contains("Pilz"))
    );
    assert_eq!(
        (od.file_info.nr_of_rx_pdo, od.file_info.nr_of_tx_pdo),
        (Some(2), Some(4))
    );
    assert_eq!(od.file_info.lss_supported, Some(true));
    let def = od.canopen_pdos(d, "pilz").unwrap_or_else(|e| panic!("{e}"));
    let pv = od.canopen_pdos(c, "pilz").unwrap_or_else(|e| panic!("{e}"));
    assert!(def.iter().all(|p| !p.fixed), "all mappings rw");
    check_map(&od, pdo(&def, 0x1600), &[(0x6040, 0), (0x60C1, 1)]);
    check_map(
        &od,
        pdo(&pv, 0x1600),
        &[(0x6040, 0), (0x6042, 0), (0x60C1, 1)],
    );
    check_map(&od, pdo(&pv, 0x1601), &obj(&[0x607A, 0x6081]));
    check_map(&od, pdo(&def, 0x1A00), &obj(&[0x6041, 0x6077, 0x6064]));
    check_map(&od, pdo(&pv, 0x1A00), &obj(&[0x6041, 0x6061]));
    check_map(&od, pdo(&pv, 0x1A01), &obj(&[0x606B, 0x606C]));
    check_map(&od, pdo(&pv, 0x1A02), &obj(&[0x6064, 0x606C]));
    for i in [0x1600, 0x1601, 0x1A00, 0x1A01, 0x1A02] {
        assert_eq!(
            pdo(&pv, i).comm.as_ref().and_then(|c| c.transmission_type),
            Some(1),
            "0x{i:04X}"
        );
    }
    assert_eq!(od.supported_modes(d).map(|m| m.0), Some(0x43));
    assert_eq!(
        modes(&od, d),
        [ProfilePosition, Velocity, InterpolatedPosition]
    );
    assert_eq!(int(&od, 0x6060, 0, c), Some(7));
    absent(
        &od,
        &[
            0x6071, 0x6072, 0x6076, 0x6087, 0x605A, 0x6007, 0x603F, 0x607E,
        ],
    );
    present(&od, &[0x6064, 0x60B2]);
    let t = od.sub(0x6077, 0).unwrap_or_else(|| panic!("0x6077"));
    assert!(t.access == Access::Ro && t.pdo_mappable());
    let mc = od.sub(0x6073, 0).unwrap_or_else(|| panic!("0x6073"));
    assert!(mc.access == Access::Rww && mc.pdo_mappable());
    assert_eq!(int(&od, 0x1016, 0, d), Some(3));
    assert!((1..=3).all(|k| int(&od, 0x1016, k, d) == Some(0)));
    let hb = od.sub(0x1017, 0).unwrap_or_else(|| panic!("0x1017"));
    assert_eq!(
        (hb.default.clone(), hb.parameter.clone()),
        (Some(Value::Unsigned(0)), Some(Value::Unsigned(100)))
    );
    assert_eq!(
        (
            hb.low_limit.as_ref().and_then(Value::as_i64),
            hb.high_limit.as_ref().and_then(Value::as_i64)
        ),
        (Some(0), Some(32767))
    );
    assert_eq!(
        (
            int(&od, 0x60C2, 1, d),
            int(&od, 0x60C2, 1, c),
            int(&od, 0x60C2, 2, c)
        ),
        (Some(8), Some(10), Some(-3))
    );
    assert_eq!(od.sub(0x2008, 0).map(|s| s.access), Some(Access::Wo));
    assert_eq!(int(&od, 0x200E, 0, d), Some(6));
    assert!(od.sub(0x2050, 0).is_some_and(|s| s.pdo_mappable()));
    present(&od, &[0x2000, 0x200C, 0x2060, 0x20A0]);
    assert_eq!(
        torque_scale(&od, c).source,
        TorqueScaleSource::NotGiven(NotGivenReason::Absent)
    );
}

#[test]
fn maxon_epos4_can_dcf() {
    let Some(dir) = devices_dir("maxon-epos4-50-15-can.dcf") else {
        return;
    };
    let od = eds::read(&dir.join("maxon-epos4-50-15-can.dcf")).unwrap_or_else(|e| panic!("{e}"));
    let (d, c) = (ValueSel::Default, ValueSel::Commissioned);
    assert_eq!(od.identity.vendor_id, Some(0xFB));
    assert_eq!(od.identity.product_code, Some(0x6552_0000));
    assert_eq!(od.identity.revision, Some(0x0170_0000));
    let def = od
        .canopen_pdos(d, "epos4")
        .unwrap_or_else(|e| panic!("{e}"));
    let pv = od
        .canopen_pdos(c, "epos4")
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        def.iter()
            .filter(|p| p.direction == PdoDirection::Rx)
            .count(),
        4
    );
    assert_eq!(
        def.iter()
            .filter(|p| p.direction == PdoDirection::Tx)
            .count(),
        4
    );
    for p in &def {
        assert!(!p.fixed);
        let max = od
            .sub(p.index, 0)
            .and_then(|s| s.high_limit.as_ref())
            .and_then(Value::as_i64);
        assert_eq!(max, Some(12), "0x{:04X}: up to 12 entries", p.index);
    }
    for (i, list) in [
        (0x1600, &[0x6040][..]),
        (0x1601, &[0x6040, 0x6060]),
        (0x1602, &[0x6040, 0x607A]),
        (0x1603, &[0x6040, 0x60FF]),
        (0x1A00, &[0x6041]),
        (0x1A01, &[0x6041, 0x6061]),
        (0x1A02, &[0x6041, 0x6064]),
        (0x1A03, &[0x6041, 0x606C]),
    ] {
        check_map(&od, pdo(&def, i), &obj(list));
    }
    for i in [0x1A01, 0x1A02, 0x1A03] {
        assert_eq!(
            pdo(&def, i).comm.as_ref().and_then(|c| c.disabled()),
            Some(true),
            "0x{i:04X}"
        );
    }
    for (i, list) in [
        (0x1600, vec![(0x6040, 0), (0x60FF, 0)]),
        (0x1601, obj(&[0x607A, 0x6081])),
        (0x1602, obj(&[0x6083, 0x6084])),
        (0x1603, obj(&[0x6071, 0x6060])),
        (0x1A00, obj(&[0x6041, 0x6061])),
        (0x1A01, obj(&[0x606B, 0x606C])),
        (0x1A02, vec![(0x6064, 0), (0x30D3, 1)]),
        (0x1A03, vec![]),
    ] {
        let p = pdo(&pv, i);
        check_map(&od, p, &list);
        assert_eq!(
            p.comm.as_ref().and_then(|c| c.transmission_type),
            Some(1),
            "0x{i:04X}"
        );
    }
    assert_eq!(od.supported_modes(c).map(|m| m.0), Some(0x3A5));
    let m = modes(&od, c);
    assert_eq!(
        m,
        [
            ProfilePosition,
            ProfileVelocity,
            Homing,
            CyclicSyncPosition,
            CyclicSyncVelocity,
            CyclicSyncTorque
        ]
    );
    let tt = od.sub(0x6071, 0).unwrap_or_else(|| panic!("0x6071"));
    assert_eq!(
        (
            tt.low_limit.as_ref().and_then(Value::as_i64),
            tt.high_limit.as_ref().and_then(Value::as_i64)
        ),
        (Some(-2000), Some(2000))
    );
    assert_eq!(
        (int(&od, 0x6076, 0, d), int(&od, 0x6076, 0, c)),
        (Some(0), Some(512_871))
    );
    assert!(od.sub(0x6077, 0).is_some_and(|s| s.pdo_mappable()));
    absent(&od, &[0x6072, 0x6087, 0x607E]);
    assert_eq!(
        (
            int(&od, 0x605A, 0, d),
            int(&od, 0x6007, 0, d),
            int(&od, 0x6060, 0, d)
        ),
        (Some(6), Some(3), Some(1))
    );
    assert!(od.sub(0x603F, 0).is_some_and(|s| s.pdo_mappable()));
    present(&od, &[0x6064, 0x3000, 0x30D2, 0x3202]);
    assert_eq!(
        (int(&od, 0x6402, 0, d), int(&od, 0x6402, 0, c)),
        (Some(10), Some(11))
    );
    assert_eq!(int(&od, 0x1016, 0, d), Some(2));
    assert_eq!(int(&od, 0x1017, 0, d), Some(0));
    assert_eq!(
        (int(&od, 0x60C2, 1, d), int(&od, 0x60C2, 2, d)),
        (Some(0), Some(-3))
    );
    for k in [1, 2] {
        let s = od.sub(0x60C2, k).unwrap_or_else(|| panic!("0x60C2:{k}"));
        assert!(s.access == Access::Rww && s.pdo_mappable(), "0x60C2:{k}");
    }
    assert_eq!(
        (int(&od, 0x3001, 1, d), int(&od, 0x3001, 1, c)),
        (Some(15_000), Some(4760))
    );
    assert_eq!(
        (int(&od, 0x3001, 5, d), int(&od, 0x3001, 5, c)),
        (Some(0), Some(107_746))
    );
    // Units: 4760 mA × 107746 µNm/A = 512871 µNm, so 0.512871 Nm rated and 0.512871 mNm per unit.
    let t = torque_scale(&od, c);
    assert_eq!(
        t.source,
        TorqueScaleSource::RatedTorqueMaxonMicroNm {
            value: 512_871,
            motor_data_agrees: Some(true)
        }
    );
    assert!((t.nm_per_unit().unwrap_or(0.0) - 0.000_512_871).abs() < 1e-12);
    assert_eq!(
        torque_scale(&od, d).source,
        TorqueScaleSource::NotGiven(NotGivenReason::Zero)
    );
}

#[test]
fn nanotec_c5_e_eds() {
    let Some(dir) = devices_dir("nanotec-c5-e-2-09.eds") else {
        return;
    };
    let od = eds::read(&dir.join("nanotec-c5-e-2-09.eds")).unwrap_or_else(|e| panic!("{e}"));
    let d = ValueSel::Default;
    assert_eq!(
        (od.identity.vendor_id, od.identity.product_code),
        (Some(0x26C), Some(0x11))
    );
    let ps = od
        .canopen_pdos(d, "nanotec")
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        ps.iter()
            .filter(|p| p.direction == PdoDirection::Rx)
            .count(),
        8
    );
    assert_eq!(
        ps.iter()
            .filter(|p| p.direction == PdoDirection::Tx)
            .count(),
        8
    );
    for (i, list) in [
        (0x1600, &[0x6040, 0x6060][..]),
        (0x1601, &[0x607A, 0x6081]),
        (0x1602, &[0x6042]),
        (0x1603, &[0x60FE]),
        (0x1A00, &[0x6041, 0x6061]),
        (0x1A01, &[0x6064]),
        (0x1A02, &[0x6044]),
        (0x1A03, &[0x60FD]),
    ] {
        check_map(&od, pdo(&ps, i), &obj(list));
    }
    for p in &ps {
        assert!(!p.fixed);
        let n = p.index & 0x1FF;
        let comm = p
            .comm
            .as_ref()
            .unwrap_or_else(|| panic!("0x{:04X}", p.index));
        assert_eq!(comm.transmission_type, Some(0xFF), "0x{:04X}", p.index);
        if p.direction == PdoDirection::Tx {
            assert_eq!(comm.inhibit_time, Some(0x64), "0x{:04X}", p.index);
        }
        if n >= 4 {
            assert!(p.entries.is_empty(), "0x{:04X} empty", p.index);
            let want = match p.direction {
                PdoDirection::Rx => 0x8000_0000,
                PdoDirection::Tx => 0xC000_0000,
            };
            assert_eq!(
                comm.cob_id,
                Some(Value::Unsigned(want)),
                "0x{:04X}",
                p.index
            );
        }
    }
    assert_eq!(od.supported_modes(d).map(|m| m.0), Some(0x3EF));
    assert!(modes(&od, d).contains(&ProfileTorque) && modes(&od, d).contains(&CyclicSyncTorque));
    let tt = od.sub(0x6071, 0).unwrap_or_else(|| panic!("0x6071"));
    assert!(tt.access == Access::Rww && tt.pdo_mappable());
    absent(&od, &[0x6076]);
    assert_eq!(
        (
            int(&od, 0x6072, 0, d),
            int(&od, 0x6087, 0, d),
            int(&od, 0x6073, 0, d)
        ),
        (Some(100), Some(100), Some(1000))
    );
    assert!(
        od.sub(0x6075, 0).is_some_and(|s| s.default.is_none()),
        "0x6075 default empty"
    );
    present(&od, &[0x6077, 0x603F, 0x6064, 0x2300]);
    assert_eq!(
        (
            int(&od, 0x607E, 0, d),
            int(&od, 0x605A, 0, d),
            int(&od, 0x6007, 0, d)
        ),
        (Some(0), Some(2), Some(1))
    );
    assert_eq!(int(&od, 0x1016, 0, d), Some(1));
    assert_eq!(int(&od, 0x1017, 0, d), Some(0));
    assert_eq!(
        (int(&od, 0x60C2, 1, d), int(&od, 0x60C2, 2, d)),
        (Some(1), Some(-3))
    );
    assert_eq!(int(&od, 0x3202, 0, d), Some(0));
    assert_eq!(
        (
            int(&od, 0x2030, 0, d),
            int(&od, 0x2031, 0, d),
            int(&od, 0x203B, 1, d)
        ),
        (Some(50), Some(1000), Some(1000))
    );
    // No 0x6076: the scale is relative to the rated current, which the file does not turn into Nm.
    assert_eq!(
        torque_scale(&od, d).source,
        TorqueScaleSource::NotGiven(NotGivenReason::Absent)
    );
}

fn esi_device(
    file: &str,
    pick: impl Fn(&esi::EsiFile) -> Option<&EsiDevice>,
    check: impl Fn(&EsiDevice),
) {
    let Some(dir) = devices_dir(file) else { return };
    let f = esi::read(&dir.join(file)).unwrap_or_else(|e| panic!("{e}"));
    let d = pick(&f).unwrap_or_else(|| panic!("{file}: device not found"));
    check(d);
}

fn assigned(d: &EsiDevice, dir: PdoDirection) -> &PdoMap {
    let a = d.default_assignment(dir);
    assert_eq!(
        a.pdos.len(),
        1,
        "{dir:?} default assignment {:04X?}",
        a.pdos
    );
    d.pdo(a.pdos[0])
        .unwrap_or_else(|| panic!("assigned PDO 0x{:04X}", a.pdos[0]))
}

#[test]
fn elmo_gold_esi() {
    let Some(dir) = devices_dir("elmo-gold-ecat-00010420.xml") else {
        return;
    };
    let f = esi::read(&dir.join("elmo-gold-ecat-00010420.xml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(f.devices.len(), 4, "two boot-loader and two drive entries");
    let d = f
        .find(0x0003_0924, 0x0001_0420)
        .unwrap_or_else(|| panic!("the GCON drive"));
    assert_eq!(
        f.device(2, "elmo").ok().map(|x| x.od.identity.revision),
        Some(Some(0x0001_0420))
    );
    assert!(f.device(4, "elmo").is_err(), "--device 4 is out of range");
    let od = &d.od;
    let def = ValueSel::Default;
    assert_eq!(od.identity.vendor_id, Some(0x9A));
    assert!(
        od.identity
            .product_name
            .as_deref()
            .is_some_and(|n| n.contains("Gold EtherCAT GCON Drive"))
    );
    let coe = d.mailbox.coe.unwrap_or_else(|| panic!("CoE"));
    assert!(coe.sdo_info && coe.pdo_assign && coe.pdo_config && !coe.complete_access);
    assert!(d.mailbox.eoe && d.mailbox.foe);
    let rx = assigned(d, PdoDirection::Rx);
    assert_eq!((rx.index, rx.sm), (0x1600, Some(2)));
    check_map(od, rx, &obj(&[0x607A, 0x60FE, 0x6040]));
    let tx = assigned(d, PdoDirection::Tx);
    assert_eq!((tx.index, tx.sm), (0x1A00, Some(3)));
    check_map(od, tx, &obj(&[0x6064, 0x60FD, 0x6041]));
    for p in [rx, tx] {
        assert!(
            p.objects()
                .iter()
                .all(|(i, _)| ![0x6060, 0x6061, 0x6071, 0x6077].contains(i))
        );
    }
    for i in 0x1600..=0x1606u16 {
        let p = pdo(&d.rx_pdos, i);
        assert!(p.fixed, "0x{i:04X} fixed");
        for j in (0x1600..=0x1606u16).filter(|j| *j != i) {
            assert!(p.exclude.contains(&j), "0x{i:04X} excludes 0x{j:04X}");
        }
    }
    assert!((0x1A00..=0x1A04u16).all(|i| pdo(&d.tx_pdos, i).fixed));
    check_map(od, pdo(&d.rx_pdos, 0x1602), &obj(&[0x6071, 0x6040]));
    check_map(
        od,
        pdo(&d.rx_pdos, 0x1605),
        &obj(&[0x607A, 0x60FF, 0x6071, 0x6072, 0x6040, 0x6060]),
    );
    check_map(
        od,
        pdo(&d.tx_pdos, 0x1A02),
        &obj(&[0x6064, 0x6077, 0x6041, 0x6061]),
    );
    assert!(pdo(&d.tx_pdos, 0x1A04).entry(0x60F4, 0).is_some());
    check_map(od, pdo(&d.rx_pdos, 0x160C), &obj(&[0x6071]));
    check_map(od, pdo(&d.tx_pdos, 0x1A13), &obj(&[0x6077]));
    check_map(od, pdo(&d.tx_pdos, 0x1A26), &obj(&[0x603F]));
    assert!(
        d.rx_pdos
            .iter()
            .chain(&d.tx_pdos)
            .filter(|p| (p.index & 0xFF) >= 0x0A)
            .all(|p| p.fixed)
    );
    let free: Vec<u16> = d
        .rx_pdos
        .iter()
        .chain(&d.tx_pdos)
        .filter(|p| !p.fixed)
        .map(|p| p.index)
        .collect();
    assert_eq!(free, [0x1607, 0x1608, 0x1A07, 0x1A08]);
    let cmds: Vec<(u16, u8, Option<u64>, Vec<String>)> = d
        .init_cmds
        .iter()
        .map(|c| (c.index, c.sub, c.value_le(), c.transitions.clone()))
        .collect();
    assert_eq!(
        cmds,
        [
            (0x6060, 0, Some(8), vec!["PS".to_owned()]),
            (0x60C2, 1, Some(2), vec!["PS".to_owned()])
        ]
    );
    // sead's own choices override: writing 0x6060 itself overrides the first.
    assert!(
        d.init_cmds[0].overridden_by(&[(0x6060, 0)])
            && !d.init_cmds[1].overridden_by(&[(0x6060, 0)])
    );
    let dc: Vec<(&str, u16)> = d
        .dc_op_modes
        .iter()
        .map(|m| (m.name.as_str(), m.assign_activate))
        .collect();
    assert_eq!(dc, [("DC Sync", 0x0300), ("DC Off", 0x0000)]);
    assert_eq!(od.uint(0x1C32, 1, def), Some(2));
    assert_eq!(od.uint(0x1C32, 2, def), Some(1_000_000));
    assert_eq!(od.uint(0x1C32, 4, def), Some(7));
    assert_eq!(d.min_cycle_time_ns(), Some(250_000));
    present(
        od,
        &[
            0x6007, 0x603F, 0x605B, 0x605C, 0x605D, 0x605E, 0x6072, 0x6073, 0x6075, 0x6077, 0x607E,
            0x6080, 0x6087, 0x60B2, 0x60C2,
        ],
    );
    assert_eq!(int(od, 0x605A, 0, def), Some(2));
    assert!(
        od.contains(0x6076) && od.value(0x6076, 0, def).is_none(),
        "0x6076 without default"
    );
    assert!(
        od.contains(0x6502) && od.supported_modes(def).is_none(),
        "0x6502 without default"
    );
    absent(od, &[0x6088, 0x60E0, 0x60E1, 0x1016, 0x1017]);
    assert_eq!(
        torque_scale(od, def).source,
        TorqueScaleSource::NotGiven(NotGivenReason::NoValue)
    );
}

#[test]
fn inovance_sv660n_esi() {
    esi_device(
        "inovance-sv660n.xml",
        |f| f.devices.first(),
        |d| {
            let od = &d.od;
            let def = ValueSel::Default;
            assert_eq!(
                (
                    od.identity.vendor_id,
                    od.identity.product_code,
                    od.identity.revision
                ),
                (Some(0x0010_0000), Some(0x000C_010D), Some(0x0001_0000))
            );
            let coe = d.mailbox.coe.unwrap_or_else(|| panic!("CoE"));
            assert!(!coe.sdo_info && coe.pdo_assign && coe.pdo_config && !coe.complete_access);
            assert!(d.mailbox.eoe);
            let cmds: Vec<(u16, u8, Option<u64>)> = d
                .init_cmds
                .iter()
                .map(|c| (c.index, c.sub, c.value_le()))
                .collect();
            assert_eq!(cmds, [(0x6060, 0, Some(8))]);
            assert!(d.init_cmds[0].transitions.iter().any(|t| t == "PS"));
            let rx = assigned(d, PdoDirection::Rx);
            assert!(rx.index == 0x1701 && rx.fixed);
            check_map(od, rx, &obj(&[0x6040, 0x607A, 0x60B8, 0x60FE]));
            let tx = assigned(d, PdoDirection::Tx);
            assert!(tx.index == 0x1B01 && tx.fixed);
            check_map(
                od,
                tx,
                &obj(&[
                    0x603F, 0x6041, 0x6064, 0x6077, 0x60F4, 0x60B9, 0x60BA, 0x60BC, 0x60FD,
                ]),
            );
            assert!(tx.entry(0x6061, 0).is_none());
            let p1702 = pdo(&d.rx_pdos, 0x1702);
            assert!(
                [0x6071, 0x6060, 0x607F]
                    .iter()
                    .all(|i| p1702.entry(*i, 0).is_some())
            );
            assert!(
                [0x60E0, 0x60E1]
                    .iter()
                    .all(|i| pdo(&d.rx_pdos, 0x1703).entry(*i, 0).is_some())
            );
            assert!(pdo(&d.rx_pdos, 0x1704).entry(0x6071, 0).is_some());
            assert!(pdo(&d.rx_pdos, 0x1705).entry(0x60B2, 0).is_some());
            assert!((0x1701..=0x1705).all(|i| pdo(&d.rx_pdos, i).fixed));
            assert!((0x1B01..=0x1B04).all(|i| pdo(&d.tx_pdos, i).fixed));
            let c1600 = pdo(&d.rx_pdos, 0x1600);
            assert!(!c1600.fixed && !pdo(&d.tx_pdos, 0x1A00).fixed);
            check_map(od, c1600, &obj(&[0x6040, 0x607A, 0x60B8]));
            for set in [&d.rx_pdos, &d.tx_pdos] {
                for p in set.iter() {
                    for q in set.iter().filter(|q| q.index != p.index) {
                        assert!(
                            p.exclude.contains(&q.index),
                            "0x{:04X} excludes 0x{:04X}",
                            p.index,
                            q.index
                        );
                    }
                }
            }
            assert!(
                (1..=1).all(|k| od.sub(0x1C12, k).is_some_and(|s| s.access == Access::Rw)),
                "0x1C12 subitems rw"
            );
            let dc: Vec<(&str, u16)> = d
                .dc_op_modes
                .iter()
                .map(|m| (m.name.as_str(), m.assign_activate))
                .collect();
            assert_eq!(dc, [("DC", 0x0300)]);
            assert_eq!(od.uint(0x1C33, 4, def), Some(4));
            // DefaultData `0004` is little-endian 0x0400 (the sheet's probable byte-order slip), read as written.
            assert_eq!(od.uint(0x1C32, 4, def), Some(0x0400));
            assert_eq!(od.supported_modes(def).map(|m| m.0), Some(0x3AD));
            assert_eq!(
                modes(od, def),
                [
                    ProfilePosition,
                    ProfileVelocity,
                    ProfileTorque,
                    Homing,
                    CyclicSyncPosition,
                    CyclicSyncVelocity,
                    CyclicSyncTorque
                ]
            );
            // The sheet writes the range as 0xF040..0x0FA0 "(−4000..4000)"; 0xF040 in INT16 is −4032 (−4000
            // would be 0xF060): the hex is the file's fact, the decimal a slip. The upper bound is 4000.
            for i in [0x6071, 0x6074, 0x6077] {
                let s = od.sub(i, 0).unwrap_or_else(|| panic!("0x{i:04X}"));
                let low = s.low_limit.as_ref().and_then(Value::as_i64);
                assert_eq!(
                    low.map(|v| v as u16),
                    Some(0xF040),
                    "0x{i:04X} low limit bits"
                );
                assert_eq!(
                    (low, s.high_limit.as_ref().and_then(Value::as_i64)),
                    (Some(-4032), Some(4000)),
                    "0x{i:04X}"
                );
            }
            assert_eq!(int(od, 0x6072, 0, def), Some(3500));
            assert_eq!(
                od.sub(0x6072, 0)
                    .and_then(|s| s.high_limit.as_ref())
                    .and_then(Value::as_i64),
                Some(4000)
            );
            assert_eq!(
                (int(od, 0x60E0, 0, def), int(od, 0x60E1, 0, def)),
                (Some(3500), Some(3500))
            );
            assert_eq!(od.uint(0x6087, 0, def), Some(0xFFFF_FFFF));
            absent(od, &[0x6076, 0x6075, 0x6073, 0x6080, 0x60C2, 0x6007]);
            assert_eq!(
                (int(od, 0x605A, 0, def), int(od, 0x607E, 0, def)),
                (Some(2), Some(0))
            );
            assert!(
                od.sub(0x603F, 0)
                    .is_some_and(|s| s.pdo_mapping == Some(sead_od::PdoMapping::Tx))
            );
            present(od, &[0x6064]);
            // Sm attribute (0x1701) vs 0x1C12 default (0 entries): with PdoAssign the Sm attribute wins.
            let a = d.default_assignment(PdoDirection::Rx);
            assert_eq!(
                (a.source, a.disagreeing),
                (
                    AssignmentSource::SmAttribute,
                    Some((AssignmentSource::Dictionary, vec![]))
                )
            );
            assert_eq!(
                torque_scale(od, def).source,
                TorqueScaleSource::NotGiven(NotGivenReason::Absent)
            );
        },
    );
}

#[test]
fn ingenia_everest_esi() {
    esi_device(
        "ingenia-everest-xcr-e.xml",
        |f| f.devices.first(),
        |d| {
            let od = &d.od;
            let def = ValueSel::Default;
            assert_eq!(
                (
                    od.identity.vendor_id,
                    od.identity.product_code,
                    od.identity.revision
                ),
                (Some(0x29C), Some(46_338_049), Some(327_700))
            );
            let coe = d.mailbox.coe.unwrap_or_else(|| panic!("CoE"));
            assert!(
                coe.sdo_info
                    && coe.complete_access
                    && coe.pdo_assign
                    && coe.pdo_config
                    && coe.segmented_sdo
            );
            assert!(d.mailbox.eoe && d.mailbox.foe);
            assert_eq!(od.objects.len(), 527);
            assert_eq!(
                od.objects
                    .keys()
                    .filter(|i| (0x2000..0x3000).contains(*i))
                    .count(),
                458
            );
            assert!(
                d.rx_pdos.iter().chain(&d.tx_pdos).all(|p| !p.fixed),
                "all Fixed=0"
            );
            let rx = assigned(d, PdoDirection::Rx);
            assert_eq!(rx.index, 0x1600);
            check_map(od, rx, &obj(&[0x6040, 0x607A, 0x60FF, 0x6060]));
            let tx = assigned(d, PdoDirection::Tx);
            assert_eq!(tx.index, 0x1A00);
            check_map(od, tx, &obj(&[0x6041, 0x6064, 0x606C, 0x6061]));
            for set in [&d.rx_pdos, &d.tx_pdos] {
                assert_eq!(set.len(), 3);
                for p in set.iter() {
                    for q in set.iter().filter(|q| q.index != p.index) {
                        assert!(
                            p.exclude.contains(&q.index),
                            "0x{:04X} excludes 0x{:04X}",
                            p.index,
                            q.index
                        );
                    }
                }
            }
            // The Sm attributes name 0x1600/0x1A00, the 0x1C12/0x1C13 defaults hold 0 entries: Sm wins.
            assert_eq!(
                (od.uint(0x1C12, 0, def), od.uint(0x1C13, 0, def)),
                (Some(0), Some(0))
            );
            for dir in [PdoDirection::Rx, PdoDirection::Tx] {
                let a = d.default_assignment(dir);
                assert_eq!(
                    (a.source, a.disagreeing),
                    (
                        AssignmentSource::SmAttribute,
                        Some((AssignmentSource::Dictionary, vec![]))
                    )
                );
            }
            assert!(
                d.rx_pdos
                    .iter()
                    .chain(&d.tx_pdos)
                    .filter(|p| p.sm.is_some())
                    .all(|p| p.entry(0x6071, 0).is_none() && p.entry(0x6077, 0).is_none())
            );
            let dc: Vec<(&str, u16)> = d
                .dc_op_modes
                .iter()
                .map(|m| (m.name.as_str(), m.assign_activate))
                .collect();
            assert_eq!(dc, [("Synchron", 0x0), ("DCSync", 0x300)]);
            assert_eq!(
                (od.uint(0x1C32, 4, def), od.uint(0x1C33, 4, def)),
                (Some(0x401F), Some(0x401F))
            );
            assert_eq!(d.min_cycle_time_ns(), Some(100_000));
            assert_eq!(od.supported_modes(def).map(|m| m.0), Some(0xF03E5));
            assert_eq!(
                modes(od, def),
                [
                    ProfilePosition,
                    ProfileVelocity,
                    Homing,
                    InterpolatedPosition,
                    CyclicSyncPosition,
                    CyclicSyncVelocity,
                    CyclicSyncTorque
                ]
            );
            assert_eq!(od.supported_modes(def).map(|m| m.vendor_bits()), Some(0xF));
            present(od, &[0x6071, 0x6077, 0x60B2, 0x6064, 0x200F, 0x580F]);
            absent(od, &[0x6072, 0x6087, 0x603F, 0x607E]);
            assert_eq!(
                (
                    int(od, 0x6073, 0, def),
                    int(od, 0x6075, 0, def),
                    int(od, 0x6076, 0, def)
                ),
                (Some(40), Some(10_000), Some(1000))
            );
            assert_eq!(
                (
                    int(od, 0x605A, 0, def),
                    int(od, 0x6007, 0, def),
                    int(od, 0x605D, 0, def)
                ),
                (Some(5), Some(1), Some(0))
            );
            assert_eq!(
                (int(od, 0x60C2, 1, def), int(od, 0x60C2, 2, def)),
                (Some(1), Some(0))
            );
            let t = torque_scale(od, def);
            assert_eq!(
                t.source,
                TorqueScaleSource::RatedTorqueCia402 { value: 1000 }
            );
            assert_eq!(t.nm_per_unit(), Some(0.001));
        },
    );
}

#[test]
fn synapticon_somanet_esi() {
    esi_device(
        "synapticon-somanet-cia402.xml",
        |f| f.devices.first(),
        |d| {
            let od = &d.od;
            let def = ValueSel::Default;
            assert_eq!(
                (
                    od.identity.vendor_id,
                    od.identity.product_code,
                    od.identity.revision
                ),
                (Some(0x22D2), Some(0x201), Some(0x0A00_0002))
            );
            let coe = d.mailbox.coe.unwrap_or_else(|| panic!("CoE"));
            assert!(coe.sdo_info && !coe.pdo_assign && !coe.pdo_config && !coe.complete_access);
            assert!(d.mailbox.foe);
            assert!(d.rx_pdos.iter().chain(&d.tx_pdos).all(|p| p.fixed));
            for i in [0x1C12, 0x1C13, 0x1600] {
                assert!(
                    od.object(i)
                        .is_some_and(|o| o.subs.values().all(|s| s.access == Access::Ro)),
                    "0x{i:04X} ro"
                );
            }
            assert_eq!(
                (od.uint(0x1C12, 0, def), od.uint(0x1C12, 1, def)),
                (Some(1), Some(0x1600))
            );
            assert_eq!(
                (od.uint(0x1C13, 0, def), od.uint(0x1C13, 1, def)),
                (Some(1), Some(0x1A00))
            );
            let rx = assigned(d, PdoDirection::Rx);
            assert_eq!((rx.index, rx.byte_len()), (0x1600, 29));
            let lead = obj(&[0x6040, 0x6060, 0x6071, 0x607A, 0x60FF, 0x2300, 0x2A01]);
            check_map(
                od,
                &PdoMap {
                    entries: rx.entries[..lead.len()].to_vec(),
                    ..rx.clone()
                },
                &lead,
            );
            assert_eq!(rx.entries.last().map(|e| e.index), Some(0x2FFE));
            assert_eq!(
                rx.entries.iter().filter(|e| e.bit_len == 1).count(),
                4,
                "DO1-4 bits"
            );
            assert_eq!(
                rx.entries
                    .iter()
                    .filter(|e| e.is_padding())
                    .map(|e| e.bit_len)
                    .collect::<Vec<_>>(),
                [7, 7, 7, 7]
            );
            let tx = assigned(d, PdoDirection::Tx);
            assert_eq!((tx.index, tx.byte_len()), (0x1A00, 45));
            let lead = obj(&[0x6041, 0x6061, 0x6064, 0x606C, 0x6077, 0x230A, 0x230B]);
            check_map(
                od,
                &PdoMap {
                    entries: tx.entries[..lead.len()].to_vec(),
                    ..tx.clone()
                },
                &lead,
            );
            let tail: Vec<u16> = tx.entries.iter().rev().take(2).map(|e| e.index).collect();
            assert_eq!(tail, [0x2FFD, 0x2FFF]);
            assert!(tx.entry(0x2A03, 0).is_some());
            let a = d.default_assignment(PdoDirection::Rx);
            assert_eq!(
                (a.source, a.disagreeing),
                (AssignmentSource::Dictionary, None)
            );
            let dc: Vec<(&str, u16)> = d
                .dc_op_modes
                .iter()
                .map(|m| (m.name.as_str(), m.assign_activate))
                .collect();
            assert_eq!(dc, [("Synchron", 0x0), ("DC", 0x300)]);
            absent(
                od,
                &[
                    0x1C32, 0x1C33, 0x605A, 0x605B, 0x605C, 0x605D, 0x605E, 0x6007, 0x6087, 0x60B2,
                    0x60C2,
                ],
            );
            assert_eq!(d.min_cycle_time_ns(), None);
            assert_eq!(od.supported_modes(def).map(|m| m.0), Some(0x380));
            assert_eq!(
                modes(od, def),
                [CyclicSyncPosition, CyclicSyncVelocity, CyclicSyncTorque]
            );
            present(od, &[0x6071, 0x6077, 0x603F, 0x6064]);
            assert_eq!(
                (
                    int(od, 0x6072, 0, def),
                    int(od, 0x6073, 0, def),
                    int(od, 0x6080, 0, def),
                    int(od, 0x607E, 0, def)
                ),
                (Some(0), Some(0), Some(0), Some(0))
            );
            assert_eq!(
                (int(od, 0x6076, 0, def), int(od, 0x6075, 0, def)),
                (Some(1), Some(1))
            );
            assert_eq!(od.sub(0x6076, 0).and_then(|s| s.unit), Some(0xFD56_0000));
            assert_eq!(od.sub(0x6075, 0).and_then(|s| s.unit), Some(0xFD04_0000));
            present(
                od,
                &[
                    0x2001, 0x2003, 0x2004, 0x2006, 0x2010, 0x2011, 0x2012, 0x2100, 0x2201,
                ],
            );
            // 0x6076 = 1 with unit milli-newton-metre: 1 mNm rated, 1 µNm per unit (mis-scaled until written).
            let t = torque_scale(od, def);
            assert_eq!(
                t.source,
                TorqueScaleSource::RatedTorqueWithUnit {
                    value: 1,
                    unit_code: 0xFD56_0000
                }
            );
            assert!((t.nm_per_unit().unwrap_or(0.0) - 1e-6).abs() < 1e-15);
        },
    );
}

#[test]
fn epos4_ethercat_yaml_is_there_and_not_a_description() {
    let Some(dir) = devices_dir("maxon-epos4-50-5-ethercat.yaml") else {
        return;
    };
    let text = std::fs::read_to_string(dir.join("maxon-epos4-50-5-ethercat.yaml"))
        .unwrap_or_else(|e| panic!("{e}"));
    // A driver's slave config, not an EDS/ESI: only its identity lines are checked, nothing is parsed.
    assert!(text.contains("vendor_id: 0x000000fb") && text.contains("product_id: 0x63500000"));
    assert!(text.contains("assign_activate: 0x0300"));
    assert!(eds::parse(&text, "yaml").is_err(), "a YAML file is no EDS");
}
