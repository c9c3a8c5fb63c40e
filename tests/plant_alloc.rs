//! `Sea::step`, `sample` and `state` allocate nothing: counted with a global allocator in this test binary.

use sead_test_support::alloc as alloc_count;

#[global_allocator]
static GLOBAL: alloc_count::Counting = alloc_count::Counting;

use sead::plant::{HumanMotion, Sea, SeaParams, SensorParams};

#[test]
fn stepping_sampling_and_reading_the_state_allocate_nothing() {
    let motions = [
        HumanMotion::Fixed,
        HumanMotion::Free,
        HumanMotion::Hold { q_rad: 0.2 },
        HumanMotion::MoveBetween {
            q_a_rad: 0.0,
            q_b_rad: 0.5,
            dwell_s: 0.2,
            move_s: 0.3,
        },
        HumanMotion::PushRelease {
            q_rad: 0.3,
            push_s: 0.2,
            hold_s: 0.2,
            release_s: 0.2,
        },
    ];
    let mut sea = Sea::new(
        SeaParams::default(),
        SensorParams::default(),
        HumanMotion::Fixed,
        3,
    );
    let (allocations, checksum) = alloc_count::allocations_in(|| {
        let mut checksum = 0.0;
        for motion in motions {
            sea.set_human(motion);
            for k in 0..1000 {
                sea.step(if k % 300 < 150 { 2.0 } else { -2.0 }, 1e-3);
                let raw = sea.sample();
                checksum += f64::from(raw.spring_adc) + sea.state().force_n;
            }
        }
        checksum
    });
    assert!(checksum.is_finite());
    alloc_count::assert_counting();
    assert_eq!(allocations, 0, "allocations in the plant's step path");
}
