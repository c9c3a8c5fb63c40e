//! The simulator never panics on arbitrary traffic, and whatever it is sent it keeps its promises: a
//! finite, limited current command, torque only in operation enabled or while a quick stop / fault reaction
//! ramps it down (never up), frames in CiA 301 shapes. The traffic includes the master's heartbeat and SDO
//! writes of the supervision objects, and time passes, so consumer heartbeat timeouts and their reactions
//! happen too.

use proptest::prelude::*;
use sead::io::can::CanFrame;
use sead::io::cia402::Cia402State;
use sead::sim::{SimNode, SimOutput, SimParams};

/// Frames biased toward the ids the node listens to, with any payload.
fn any_frame() -> impl Strategy<Value = CanFrame> {
    let id = prop_oneof![
        Just(0x000u32),
        Just(0x080),
        Just(0x201),
        Just(0x601),
        Just(0x77F),
        0u32..=0x7FF
    ];
    (id, proptest::collection::vec(any::<u8>(), 0..=8))
        .prop_map(|(id, data)| CanFrame::new(id, &data).unwrap())
}

/// Expedited SDO downloads of the objects that decide what torque the drive applies, with any value.
fn sdo_write() -> impl Strategy<Value = CanFrame> {
    let index = prop::sample::select(vec![
        0x1016u16, 0x6007, 0x605A, 0x605E, 0x6060, 0x6072, 0x6073, 0x6087, 0x6040, 0x6071,
    ]);
    (
        index,
        prop::sample::select(vec![0x23u8, 0x2B, 0x2F]),
        any::<u32>(),
    )
        .prop_map(|(index, cs, v)| {
            let i = index.to_le_bytes();
            let sub = u8::from(index == 0x1016);
            let d = v.to_le_bytes();
            CanFrame::new(0x601, &[cs, i[0], i[1], sub, d[0], d[1], d[2], d[3]]).unwrap()
        })
}

/// RPDO1 with a 402 device-control command and any target torque.
fn rpdo() -> impl Strategy<Value = CanFrame> {
    let cw = prop::sample::select(vec![0x06u16, 0x07, 0x0F, 0x02, 0x00, 0x80]);
    (cw, any::<i16>()).prop_map(|(cw, t)| {
        let (c, t) = (cw.to_le_bytes(), t.to_le_bytes());
        CanFrame::new(0x201, &[c[0], c[1], t[0], t[1]]).unwrap()
    })
}

fn frame() -> impl Strategy<Value = CanFrame> {
    prop_oneof![
        6 => any_frame(),
        2 => sdo_write(),
        4 => rpdo(),
        // CST mode, NMT start.
        1 => Just(CanFrame::new(0x601, &[0x2F, 0x60, 0x60, 0, 10, 0, 0, 0]).unwrap()),
        1 => Just(CanFrame::new(0x000, &[0x01, 0]).unwrap()),
        2 => Just(CanFrame::new(0x080, &[]).unwrap()),
        // Consumer heartbeat of node 0x7F at 5 ms, quick stop on its loss; the master's heartbeat.
        1 => Just(CanFrame::new(0x601, &[0x23, 0x16, 0x10, 1, 5, 0, 0x7F, 0]).unwrap()),
        1 => Just(CanFrame::new(0x601, &[0x2B, 0x07, 0x60, 0, 3, 0, 0, 0]).unwrap()),
        1 => Just(CanFrame::new(0x77F, &[5]).unwrap()),
    ]
}

fn ramps(s: Cia402State) -> bool {
    matches!(
        s,
        Cia402State::QuickStopActive | Cia402State::FaultReactionActive
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn arbitrary_traffic_keeps_the_drive_sane(
        frames in proptest::collection::vec((frame(), 0u64..3_000_000), 1..300)
    ) {
        let p = SimParams::default();
        let limit_a = p.sea.drive.current_limit_a;
        let mut node = SimNode::new(&p).unwrap();
        let mut now = 0u64;
        let mut prev: Option<(Cia402State, f64)> = None;
        for (f, dt) in frames {
            now += dt;
            node.handle(&f, now);
            node.poll(now);
            let i = node.current_command_a();
            let state = node.power_state();
            prop_assert!(i.is_finite() && i.abs() <= limit_a + 1e-9, "current {}", i);
            if state != Cia402State::OperationEnabled && !ramps(state) {
                prop_assert_eq!(i, 0.0);
            }
            // A ramp only ever goes down.
            let ramp = node.ramp_permille().unwrap_or(0.0);
            prop_assert!(ramp.is_finite());
            if let Some((s, r)) = prev
                && ramps(s)
                && ramps(state)
            {
                prop_assert!(ramp.abs() <= r.abs(), "ramp {} after {}", ramp, r);
            }
            prev = Some((state, ramp));
            while let Some(out) = node.pop() {
                if let SimOutput::Frame(o) = out {
                    let expected_len = match o.id() {
                        0x701 => 1,
                        0x581 | 0x081 | 0x181 => 8,
                        0x120 => 8,
                        other => return Err(TestCaseError::fail(format!("unexpected id {other:#x}"))),
                    };
                    prop_assert_eq!(o.len(), expected_len, "{:?}", o);
                }
            }
            let st = node.plant().state();
            prop_assert!(st.force_n.is_finite() && st.current_a.is_finite());
        }
    }
}
