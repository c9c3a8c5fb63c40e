//! The 1 kHz path allocates nothing: every controller's `step` (including the first, which designs the ZOH
//! observer and the Tustin filters), `retune`, `switch` and the reference sources, under a counting allocator
//! (this thread only: the test harness allocates on its own threads whenever it likes).

use sead_test_support::alloc as alloc_count;

#[global_allocator]
static GLOBAL: alloc_count::Counting = alloc_count::Counting;

use sead::control::*;

#[test]
fn control_path_does_not_allocate() {
    alloc_count::assert_counting();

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
    let (allocations, sum) = alloc_count::allocations_in(|| {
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
        sum
    });
    assert!(sum.is_finite());
    assert_eq!(allocations, 0, "allocations in the control path");
}
