//! One `step` of each controller (after a warm-up so the ZOH matrices and filters are designed).

use criterion::{Criterion, criterion_group, criterion_main};
use sead::control::{Controller, ControllerKind, ForceController, Gains, Reference, Trajectory};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let traj = Trajectory::Sine {
        offset: 0.0,
        amplitude: 40.0,
        hz: 3.0,
    };
    for kind in ControllerKind::ALL {
        let mut ctrl = Controller::new(Gains::default_for(kind)).expect("default gains are valid");
        let refs: [Reference; 1000] = core::array::from_fn(|k| traj.eval(k as f64 * 1e-3));
        let mut k = 0usize;
        let mut step = |ctrl: &mut Controller| {
            let r = &refs[k % refs.len()];
            k += 1;
            ctrl.step(black_box(r.f * 0.9), black_box(r), 1e-3)
                .unwrap_or(0.0)
        };
        for _ in 0..1000 {
            step(&mut ctrl);
        }
        c.bench_function(&format!("step/{}", kind.name()), |b| {
            b.iter(|| step(&mut ctrl))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
