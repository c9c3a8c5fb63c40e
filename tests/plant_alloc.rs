//! `Sea::step`, `sample` and `state` allocate nothing: counted with a global allocator in this test binary.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use sead::plant::{HumanMotion, Sea, SeaParams, SensorParams};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut checksum = 0.0;
    for motion in motions {
        sea.set_human(motion);
        for k in 0..1000 {
            sea.step(if k % 300 < 150 { 2.0 } else { -2.0 }, 1e-3);
            let raw = sea.sample();
            checksum += f64::from(raw.spring_adc) + sea.state().force_n;
        }
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(checksum.is_finite());
    assert_eq!(after - before, 0, "allocations in the plant's step path");
}
