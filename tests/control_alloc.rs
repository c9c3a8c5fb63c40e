//! The 1 kHz path allocates nothing: every controller's `step` (including the first, which designs the ZOH
//! observer and the Tustin filters), `retune`, `switch` and the reference sources, under a counting allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use sead::control::*;

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn control_path_does_not_allocate() {
    // The counter sees allocations at all.
    let probe = ALLOCS.load(Ordering::SeqCst);
    let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(4));
    assert!(ALLOCS.load(Ordering::SeqCst) > probe && v.capacity() >= 4);

    let eeso_with = |adaptation| {
        Controller::new(Gains::Eeso(EesoParams {
            adaptation,
            ..EesoParams::default()
        }))
        .unwrap()
    };
    let mut ctrls = [
        Controller::new(Gains::default_for(ControllerKind::Eeso)).unwrap(),
        eeso_with(AlphaAdaptation::Gradient { gamma: 1e3 }),
        eeso_with(AlphaAdaptation::LogNormalized {
            gamma: 150.0,
            nu: 500.0,
            highpass: 5.0,
        }),
        eeso_with(AlphaAdaptation::SigmaMod {
            gamma: 150.0,
            nu: 500.0,
            highpass: 5.0,
            sigma: 2.0,
            mean_tau_s: 5.0,
        }),
        eeso_with(AlphaAdaptation::DeadZone {
            gamma: 150.0,
            nu: 500.0,
            highpass: 5.0,
            width: 1000.0,
        }),
        Controller::new(Gains::default_for(ControllerKind::Leso)).unwrap(),
        Controller::new(Gains::default_for(ControllerKind::PidFc)).unwrap(),
        Controller::new(Gains::default_for(ControllerKind::Dobc)).unwrap(),
    ];
    let traj = Trajectory::Chirp {
        offset: 0.0,
        amplitude: 30.0,
        f0_hz: 0.1,
        f1_hz: 5.0,
        duration: 2.0,
    };
    let mut setpoint =
        Mode::Setpoint(SetpointFilter::new(PrefilterParams::default(), 0.0).unwrap());
    let mut imp = Mode::Impedance(ImpedanceParams::default());
    let retuned = Gains::Eeso(EesoParams {
        wc: 15.0,
        ..EesoParams::default()
    });
    let before = ALLOCS.load(Ordering::SeqCst);
    let mut sum = 0.0;
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        let joint = JointState {
            q: 0.1 * t.sin(),
            dq: 0.1 * t.cos(),
            ddq: -0.1 * t.sin(),
        };
        let refs = [
            traj.eval(t),
            setpoint.reference(t, &joint, 1e-3),
            imp.reference(t, &joint, 1e-3),
        ];
        for (i, c) in ctrls.iter_mut().enumerate() {
            let r = &refs[(k + i) % refs.len()];
            sum += c.step(0.9 * r.f, r, 1e-3).unwrap_or(0.0);
        }
        if k == 1000 {
            ctrls[0].retune(retuned).unwrap();
            ctrls[5]
                .switch(Gains::default_for(ControllerKind::Eeso), 1.0, 0.01)
                .unwrap();
        }
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert!(sum.is_finite());
    assert_eq!(after - before, 0, "allocations in the control path");
}
