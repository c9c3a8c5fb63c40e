//! Cost of one 1 ms plant period (4 RK4 sub-steps) and of one sensor read.

use criterion::{Criterion, criterion_group, criterion_main};
use sead::plant::{HumanMotion, Sea, SeaParams, SensorParams};
use std::hint::black_box;

fn plant_step(c: &mut Criterion) {
    let motion = HumanMotion::MoveBetween {
        q_a_rad: -0.3,
        q_b_rad: 0.3,
        dwell_s: 0.5,
        move_s: 0.5,
    };
    let mut sea = Sea::new(SeaParams::default(), SensorParams::default(), motion, 1);
    let mut k = 0u32;
    c.bench_function("plant step 1 ms (4 RK4 sub-steps)", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let cmd = if k % 2000 < 1000 { 1.0 } else { -1.0 };
            sea.step(black_box(cmd), black_box(1e-3));
        })
    });
    c.bench_function("plant sample", |b| b.iter(|| black_box(sea.sample())));
    let mut fixed = Sea::new(
        SeaParams::default(),
        SensorParams::default(),
        HumanMotion::Fixed,
        1,
    );
    c.bench_function("plant step 1 ms, joint fixed", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let cmd = if k % 2000 < 1000 { 1.0 } else { -1.0 };
            fixed.step(black_box(cmd), black_box(1e-3));
        })
    });
}

criterion_group!(benches, plant_step);
criterion_main!(benches);
