//! The emulated ESC under arbitrary traffic (proptest): raw bytes, and well-formed frames of random
//! datagrams against an ESC in INIT and in OP. It never panics, and a reply is as long as the request.

mod esc_support;

use esc_support::{ETHERCRAB_MAC, ST, esc, frame, phys, to_op};
use proptest::prelude::*;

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
    fn random_datagrams_in_op_never_panic(
        frames in proptest::collection::vec(proptest::collection::vec(datagram(), 1..6), 1..40)
    ) {
        let mut e = esc();
        to_op(&mut e);
        run_frames(e, &frames);
    }
}
