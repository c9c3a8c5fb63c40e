//! The simulator never panics on arbitrary traffic, and whatever it is sent it keeps its promises: a
//! finite, limited current command, torque only in operation enabled, frames in CiA 301 shapes.

use proptest::prelude::*;
use sead::io::can::CanFrame;
use sead::io::cia402::Cia402State;
use sead::sim::{SimNode, SimOutput, SimParams};

/// Frames biased toward the ids the node listens to, with any payload.
fn frame() -> impl Strategy<Value = CanFrame> {
    let id = prop_oneof![
        Just(0x000u32),
        Just(0x080),
        Just(0x201),
        Just(0x601),
        0u32..=0x7FF
    ];
    (id, proptest::collection::vec(any::<u8>(), 0..=8))
        .prop_map(|(id, data)| CanFrame::new(id, &data).unwrap())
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
        for (f, dt) in frames {
            now += dt;
            node.handle(&f, now);
            node.poll(now);
            let i = node.current_command_a();
            prop_assert!(i.is_finite() && i.abs() <= limit_a + 1e-9, "current {}", i);
            if node.power_state() != Cia402State::OperationEnabled {
                prop_assert_eq!(i, 0.0);
            }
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
