//! The emulated ESC under arbitrary traffic (proptest): raw bytes, and well-formed frames of random
//! datagrams against an ESC in INIT and in OP. It never panics, and a reply is as long as the request.

use sead_test_support::esc as esc_support;

use esc_support::{ETHERCRAB_MAC, ST, esc, frame, phys, to_op, to_pre_op};
use proptest::prelude::*;
use sead::sim::ethercat::esc::cmd::{BWR, FPRD, FPWR};

fn datagram() -> impl Strategy<Value = (u8, u32, Vec<u8>)> {
    let adp = prop_oneof![Just(0u16), Just(ST), Just(0xFFFF), any::<u16>()];
    let ado = prop_oneof![
        0x0000u16..0x0140,
        0x0400u16..0x0450,
        0x0500u16..0x0510,
        0x0600u16..0x0640,
        0x0800u16..0x0820,
        0x0900u16..0x09B0,
        0x1000u16..0x1200,
        any::<u16>(),
    ];
    let addr = prop_oneof![
        (adp, ado).prop_map(|(p, o)| phys(p, o)),
        (0u32..64).boxed(),
        any::<u32>().boxed(),
    ];
    (
        0u8..16,
        addr,
        proptest::collection::vec(any::<u8>(), 0..140),
    )
}

/// Datagrams that reconfigure the ESC as a MainDevice would, with arbitrary values: SyncManagers (often
/// enabled), FMMUs, AL control, SII commands, DC activation.
fn config_datagram() -> impl Strategy<Value = (u8, u32, Vec<u8>)> {
    let sm = (0u16..4, any::<u16>(), 0u16..300, any::<u8>(), any::<bool>()).prop_map(
        |(n, start, len, ctl, en)| {
            let start = if start % 2 == 0 {
                0x1000 + start % 0x600
            } else {
                start
            };
            let mut d = start.to_le_bytes().to_vec();
            d.extend_from_slice(&len.to_le_bytes());
            d.extend_from_slice(&[ctl, 0, u8::from(en), 0]);
            (FPWR, phys(ST, 0x0800 + 8 * n), d)
        },
    );
    let fmmu =
        (0u16..3, 0u32..64, 0u16..64, 0x1000u16..0x1300, 0u8..4).prop_map(|(n, l, len, p, ty)| {
            let mut d = l.to_le_bytes().to_vec();
            d.extend_from_slice(&len.to_le_bytes());
            d.extend_from_slice(&[0, 7]);
            d.extend_from_slice(&p.to_le_bytes());
            d.extend_from_slice(&[0, ty, 1, 0, 0, 0]);
            (FPWR, phys(ST, 0x0600 + 16 * n), d)
        });
    let al = any::<u16>().prop_map(|v| (BWR, phys(0, 0x0120), v.to_le_bytes().to_vec()));
    let sii = (any::<u16>(), any::<u16>()).prop_map(|(c, a)| {
        let mut d = c.to_le_bytes().to_vec();
        d.extend_from_slice(&a.to_le_bytes());
        d.extend_from_slice(&[0, 0]);
        (FPWR, phys(ST, 0x0502), d)
    });
    let dc = any::<[u8; 4]>().prop_map(|b| (FPWR, phys(ST, 0x0981), b[..1].to_vec()));
    // Whole mailbox writes (random content after a CoE-looking header) and reads.
    let mbx_write = (any::<[u8; 16]>(), 0u16..130).prop_map(|(head, len)| {
        let mut d = vec![0u8; 128];
        d[..16].copy_from_slice(&head);
        d[0..2].copy_from_slice(&len.to_le_bytes());
        d[5] = (d[5] & 0xF0) | 0x03;
        (FPWR, phys(ST, 0x1000), d)
    });
    let mbx_read = Just((FPRD, phys(ST, 0x1080), vec![0u8; 128]));
    prop_oneof![sm, fmmu, al, sii, dc, mbx_write, mbx_read]
}

fn any_datagram() -> impl Strategy<Value = (u8, u32, Vec<u8>)> {
    prop_oneof![3 => datagram(), 2 => config_datagram()]
}

fn run_frames(
    mut e: sead::sim::ethercat::Esc<sead::sim::ethercat::demo::DemoDrive>,
    frames: &[Vec<(u8, u32, Vec<u8>)>],
) {
    for (k, dgs) in frames.iter().enumerate() {
        let refs: Vec<(u8, u32, &[u8])> =
            dgs.iter().map(|(c, a, d)| (*c, *a, d.as_slice())).collect();
        let mut f = frame(ETHERCRAB_MAC, &refs);
        let len = f.len();
        let now = k as u64 * 250_000;
        if let Ok(n) = e.process_frame(&mut f, now) {
            assert_eq!(n, len);
        }
        e.poll(now + 100_000);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn raw_bytes_never_panic(mut bytes in proptest::collection::vec(any::<u8>(), 0..400), ecat in any::<bool>()) {
        let mut e = esc();
        if ecat && bytes.len() >= 14 {
            bytes[12] = 0x88;
            bytes[13] = 0xA4;
        }
        let len = bytes.len();
        if let Ok(n) = e.process_frame(&mut bytes, 0) {
            prop_assert_eq!(n, len);
        }
    }

    #[test]
    fn random_datagrams_in_init_never_panic(
        frames in proptest::collection::vec(proptest::collection::vec(datagram(), 1..6), 1..40)
    ) {
        run_frames(esc(), &frames);
    }

    #[test]
    fn random_reconfiguration_never_panics(
        frames in proptest::collection::vec(proptest::collection::vec(any_datagram(), 1..8), 1..60),
        start_in_op in any::<bool>(),
    ) {
        let mut e = esc();
        if start_in_op {
            to_op(&mut e);
        } else {
            to_pre_op(&mut e);
        }
        run_frames(e, &frames);
    }

    #[test]
    fn random_datagrams_in_op_never_panic(
        frames in proptest::collection::vec(proptest::collection::vec(datagram(), 1..6), 1..40)
    ) {
        let mut e = esc();
        to_op(&mut e);
        run_frames(e, &frames);
    }
}
