//! Property tests: generated dictionaries written as EDS/DCF and ESI (LF or CRLF, UTF-8 or Latin-1) read
//! back equal; arbitrary input never panics a reader.

use std::collections::BTreeMap;

use proptest::prelude::*;
use proptest::test_runner::Config;
use sead_od::writer::{Encoding, write_eds, write_esi};
use sead_od::{
    Access, CoeFlags, Commissioning, DataType, DcOpMode, DcTime, EsiDevice, FileInfo, Identity,
    InitCmd, Mailbox, Object, ObjectDictionary, ObjectKind, PdoDirection, PdoMap, PdoMapping,
    SubObject, SyncManager, Value, ValueKind, eds, esi, layout,
};

/// Letters, digits, punctuation, the characters XML and INI treat specially, and Latin-1 letters.
const CHARS: &[char] = &[
    'a', 'b', 'Z', 'x', '0', '7', ' ', '-', '_', '.', '/', '(', ')', '%', '&', '<', '>', '"', '\'',
    '=', ';', '#', 'é', 'ü', 'Ä', 'ß', 'µ', '°', '±', 'ñ',
];

fn text() -> impl Strategy<Value = String> {
    prop::collection::vec(prop::sample::select(CHARS), 0..14).prop_map(|v| {
        let s: String = v.into_iter().collect();
        // Readers trim values, and an empty value means "none".
        format!("T{}", s.trim_end())
    })
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Fmt {
    Eds,
    Esi,
}

fn data_type(f: Fmt) -> impl Strategy<Value = DataType> {
    use DataType::*;
    let mut v = vec![
        Boolean,
        Integer8,
        Integer16,
        Integer24,
        Integer32,
        Integer64,
        Unsigned8,
        Unsigned16,
        Unsigned24,
        Unsigned32,
        Unsigned64,
        Real32,
        Real64,
        VisibleString,
        OctetString,
    ];
    if f == Fmt::Esi {
        v.extend([Bits(3), Bits(5)]);
    }
    prop::sample::select(v)
}

fn number(dt: DataType) -> BoxedStrategy<Value> {
    match dt.kind() {
        ValueKind::Unsigned(b) => {
            let max = if b >= 64 { u64::MAX } else { (1u64 << b) - 1 };
            (0..=max).prop_map(Value::Unsigned).boxed()
        }
        ValueKind::Signed(b) => {
            let (min, max) = if b >= 64 {
                (i64::MIN, i64::MAX)
            } else {
                (-(1i64 << (b - 1)), (1i64 << (b - 1)) - 1)
            };
            (min..=max).prop_map(Value::Signed).boxed()
        }
        // Exactly representable in f32, so the ESI's 4-byte REAL holds it.
        ValueKind::Real32 | ValueKind::Real64 => (any::<i32>(), 0u32..20)
            .prop_map(|(m, e)| Value::Real(f64::from(m as f32) / f64::from(1u32 << e)))
            .boxed(),
        ValueKind::Text => text().prop_map(Value::Text).boxed(),
        ValueKind::Bytes => prop::collection::vec(any::<u8>(), 1..8)
            .prop_map(Value::Bytes)
            .boxed(),
    }
}

fn value(dt: DataType, f: Fmt) -> BoxedStrategy<Value> {
    if f == Fmt::Eds && dt == DataType::Unsigned32 {
        // COB-ID style expressions stay expressions through a write and a read.
        prop_oneof![4 => number(dt), 1 => (0u64..0x4000_0000).prop_map(Value::NodeIdPlus)].boxed()
    } else {
        number(dt)
    }
}

fn sub(f: Fmt) -> impl Strategy<Value = SubObject> {
    data_type(f).prop_flat_map(move |dt| {
        let numeric = matches!(dt.kind(), ValueKind::Unsigned(_) | ValueKind::Signed(_));
        let access = match f {
            Fmt::Eds => prop::sample::select(vec![
                Access::Ro,
                Access::Wo,
                Access::Rw,
                Access::Rwr,
                Access::Rww,
                Access::Const,
            ]),
            Fmt::Esi => prop::sample::select(vec![Access::Ro, Access::Wo, Access::Rw]),
        };
        let mapping = match f {
            Fmt::Eds => prop::option::of(Just(PdoMapping::Allowed)).boxed(),
            Fmt::Esi => prop::option::of(prop::sample::select(vec![
                PdoMapping::Rx,
                PdoMapping::Tx,
                PdoMapping::RxTx,
            ]))
            .boxed(),
        };
        let limit = move || {
            if numeric {
                prop::option::of(number(dt)).boxed()
            } else {
                Just(None).boxed()
            }
        };
        let str_bytes = 1u32..12;
        (
            text(),
            access,
            mapping,
            prop::option::of(value(dt, f)),
            prop::option::of(value(dt, f)),
            limit(),
            limit(),
            any::<u32>(),
            str_bytes,
            prop::option::of(any::<u32>()),
        )
            .prop_map(
                move |(name, access, pdo, def, pv, lo, hi, flags, nbytes, unit)| {
                    let mut s = SubObject::new(name, dt, access);
                    s.pdo_mapping = pdo;
                    s.default = def;
                    s.low_limit = lo;
                    s.high_limit = hi;
                    match f {
                        Fmt::Eds => {
                            s.parameter = pv;
                            s.obj_flags = flags;
                        }
                        Fmt::Esi => {
                            s.bit_size = Some(dt.bit_size().unwrap_or(nbytes * 8));
                            s.unit = unit;
                        }
                    }
                    s
                },
            )
    })
}

fn object(f: Fmt) -> impl Strategy<Value = Object> {
    let kinds = match f {
        Fmt::Eds => vec![ObjectKind::Var, ObjectKind::Array, ObjectKind::Record],
        Fmt::Esi => vec![ObjectKind::Var, ObjectKind::Record],
    };
    (
        prop::sample::select(kinds),
        text(),
        sub(f),
        prop::collection::btree_map(0u8..40, sub(f), 1..5),
    )
        .prop_map(move |(kind, name, var, subs)| {
            let (name, subs, obj_flags) = if kind == ObjectKind::Var {
                // A VAR is one section (EDS) or one Object (ESI): its name and flags are the object's.
                let mut v = var;
                v.name.clone_from(&name);
                let flags = v.obj_flags;
                (name, BTreeMap::from([(0, v)]), flags)
            } else {
                (name, subs, 0)
            };
            Object {
                index: 0,
                name,
                kind,
                subs,
                obj_flags,
            }
        })
}

fn objects(f: Fmt) -> impl Strategy<Value = BTreeMap<u16, Object>> {
    prop::collection::btree_map(0x2000u16..0x7000, object(f), 0..8).prop_map(|m| {
        m.into_iter()
            .map(|(i, mut o)| {
                o.index = i;
                (i, o)
            })
            .collect()
    })
}

fn eds_dictionary() -> impl Strategy<Value = ObjectDictionary> {
    let id = (
        prop::option::of(any::<u32>()),
        prop::option::of(any::<u32>()),
        prop::option::of(any::<u32>()),
        prop::option::of(text()),
        prop::option::of(text()),
        prop::option::of(text()),
    );
    let fi = (
        prop::option::of(text()),
        prop::option::of(text()),
        prop::option::of(text()),
        prop::option::of(0u16..512),
        prop::option::of(any::<bool>()),
    );
    let com = prop::option::of((
        prop::option::of(1u8..128),
        prop::option::of(text()),
        prop::option::of(any::<u32>()),
    ));
    (id, fi, com, objects(Fmt::Eds)).prop_map(|(id, fi, com, objects)| {
        let commissioning = com.map(|(node_id, node_name, lss_serial)| Commissioning {
            node_id,
            node_name,
            baudrate: Some(500),
            lss_serial,
        });
        ObjectDictionary {
            identity: Identity {
                vendor_id: id.0,
                product_code: id.1,
                revision: id.2,
                serial: commissioning.as_ref().and_then(|c| c.lss_serial),
                vendor_name: id.3,
                product_name: id.4,
                order_code: id.5,
            },
            file_info: FileInfo {
                file_name: fi.0,
                description: fi.1,
                created_by: fi.2,
                modified_by: None,
                nr_of_rx_pdo: fi.3,
                nr_of_tx_pdo: fi.3,
                lss_supported: fi.4,
            },
            commissioning,
            objects,
        }
    })
}

fn pdo_map(dir: PdoDirection) -> impl Strategy<Value = PdoMap> {
    let entry = (
        0x6000u16..0x7000,
        any::<u8>(),
        1u16..=64,
        prop::option::of(text()),
    );
    (
        0x1600u16..0x1C00,
        text(),
        any::<bool>(),
        any::<bool>(),
        prop::option::of(2u8..4),
        prop::collection::vec(0x1600u16..0x1C00, 0..3),
        prop::collection::vec(entry, 0..6),
    )
        .prop_map(
            move |(index, name, fixed, mandatory, sm, exclude, entries)| PdoMap {
                direction: dir,
                index,
                name,
                fixed,
                mandatory,
                sm,
                exclude,
                entries: layout(entries),
                comm: None,
            },
        )
}

fn dc_time() -> impl Strategy<Value = Option<DcTime>> {
    prop::option::of(
        (any::<i32>(), prop::option::of(-3i64..4)).prop_map(|(v, factor)| DcTime {
            value: i64::from(v),
            factor,
        }),
    )
}

fn esi_device(vendor: (Option<u32>, Option<String>)) -> impl Strategy<Value = EsiDevice> {
    let sm = (
        prop::sample::select(vec!["MBoxOut", "MBoxIn", "Outputs", "Inputs"]),
        prop::option::of(any::<u16>()),
        prop::option::of(any::<u8>()),
        prop::option::of(any::<u16>()),
        prop::option::of(any::<bool>()),
    )
        .prop_map(|(k, start, cb, size, en)| SyncManager {
            kind: k.to_owned(),
            start_address: start,
            control_byte: cb,
            default_size: size,
            min_size: None,
            max_size: size,
            enable: en,
        });
    let op = (
        text(),
        prop::option::of(text()),
        any::<u16>(),
        dc_time(),
        dc_time(),
        dc_time(),
    )
        .prop_map(|(name, desc, aa, c0, s0, c1)| DcOpMode {
            name,
            desc,
            assign_activate: aa,
            cycle_time_sync0: c0,
            shift_time_sync0: s0,
            cycle_time_sync1: c1,
            shift_time_sync1: None,
        });
    let cmd = (
        prop::collection::vec(prop::sample::select(vec!["IP", "PS", "SO"]), 1..3),
        any::<u16>(),
        any::<u8>(),
        prop::collection::vec(any::<u8>(), 1..5),
        any::<bool>(),
        prop::option::of(text()),
    )
        .prop_map(|(t, index, sub, data, ca, comment)| InitCmd {
            transitions: t.into_iter().map(str::to_owned).collect(),
            index,
            sub,
            data,
            complete_access: ca,
            comment,
        });
    let coe = prop::option::of(prop::array::uniform6(any::<bool>()).prop_map(|b| CoeFlags {
        sdo_info: b[0],
        pdo_assign: b[1],
        pdo_config: b[2],
        complete_access: b[3],
        segmented_sdo: b[4],
        pdo_upload: b[5],
    }));
    (
        (
            prop::option::of(any::<u32>()),
            prop::option::of(any::<u32>()),
            prop::option::of(text()),
            text(),
            prop::option::of(0u32..1000),
        ),
        objects(Fmt::Esi),
        prop::collection::vec(pdo_map(PdoDirection::Rx), 0..3),
        prop::collection::vec(pdo_map(PdoDirection::Tx), 0..3),
        prop::collection::vec(sm, 0..4),
        prop::collection::vec(op, 0..3),
        (
            coe,
            any::<bool>(),
            any::<bool>(),
            prop::collection::vec(cmd, 0..3),
        ),
    )
        .prop_map(
            move |(id, objects, rx, tx, sms, ops, (coe, eoe, foe, cmds))| EsiDevice {
                od: ObjectDictionary {
                    identity: Identity {
                        vendor_id: vendor.0,
                        product_code: id.0,
                        revision: id.1,
                        vendor_name: vendor.1.clone(),
                        product_name: id.2,
                        ..Identity::default()
                    },
                    objects,
                    ..ObjectDictionary::default()
                },
                type_name: id.3,
                profile_no: id.4,
                rx_pdos: rx,
                tx_pdos: tx,
                sync_managers: sms,
                dc_op_modes: ops,
                // InitCmds live inside the CoE element: none without it.
                init_cmds: if coe.is_some() { cmds } else { Vec::new() },
                mailbox: Mailbox {
                    coe,
                    eoe,
                    foe,
                    soe: false,
                },
            },
        )
}

fn esi_devices() -> impl Strategy<Value = Vec<EsiDevice>> {
    (prop::option::of(any::<u32>()), prop::option::of(text()))
        .prop_flat_map(|vendor| prop::collection::vec(esi_device(vendor), 1..3))
}

fn encodings() -> impl Strategy<Value = Encoding> {
    (any::<bool>(), any::<bool>()).prop_map(|(crlf, latin1)| Encoding { crlf, latin1 })
}

proptest! {
    #![proptest_config(Config { cases: 96, ..Config::default() })]

    #[test]
    fn eds_written_reads_back_equal(od in eds_dictionary(), enc in encodings()) {
        let bytes = write_eds(&od, enc).map_err(|e| TestCaseError::fail(e.to_string()))?;
        if enc.crlf {
            prop_assert!(bytes.windows(2).any(|w| w == b"\r\n"));
        }
        let back = eds::parse_bytes(&bytes, "generated.dcf").map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(back, od);
    }

    #[test]
    fn esi_written_reads_back_equal(devs in esi_devices(), enc in encodings()) {
        let bytes = write_esi(&devs, enc).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let back = esi::parse_bytes(&bytes, "generated.xml").map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(back.devices, devs);
    }

    #[test]
    fn eds_reader_never_panics(lines in prop::collection::vec(
        prop::collection::vec(prop::sample::select(vec!['[', ']', '=', ';', 'a', 'x', '0', '1', '7', 's', 'u', 'b', '$', 'N', ' ', '\r']), 0..14)
            .prop_map(|v| v.into_iter().collect::<String>()), 0..30)) {
        let text = lines.join("\n");
        let _ = eds::parse(&text, "random.eds");
    }

    #[test]
    fn eds_reader_never_panics_on_a_mutated_file(od in eds_dictionary(), cut in any::<prop::sample::Index>(), byte in any::<u8>()) {
        let mut bytes = write_eds(&od, Encoding::default()).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let at = cut.index(bytes.len());
        bytes[at] = byte;
        let _ = eds::parse_bytes(&bytes, "mutated.eds");
    }

    #[test]
    fn esi_reader_never_panics(devs in esi_devices(), cut in any::<prop::sample::Index>(), byte in any::<u8>()) {
        // A valid file with one byte changed: the reader answers Ok or a typed error, never panics.
        let mut bytes = write_esi(&devs, Encoding::default()).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let at = cut.index(bytes.len());
        bytes[at] = byte;
        let _ = esi::parse_bytes(&bytes, "mutated.xml");
    }
}
