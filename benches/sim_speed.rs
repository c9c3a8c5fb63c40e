//! Offline simulation speed: simulated seconds per wall-clock second of the paper's tracking experiments
//! (what `sea-sim experiment alpha-sweep` / `tracking` compute, tables and figure data included, SVG and
//! printing not) and of the bare closed loop (plant RK4 + sensors + EESO-MFFC). Prints one line each;
//! the median of a few repetitions.

use std::hint::black_box;
use std::time::Instant;

use sead::control::{Controller, ControllerKind, Gains, Mode, Trajectory};
use sead::experiments::tracking::{self, ALPHAS, Length, TASK_HZ};
use sead::experiments::{Setup, Tuning, run, run_named};

const REPEATS: usize = 5;

/// Median wall time (s) of `f`.
fn median_wall(mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..REPEATS)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[REPEATS / 2]
}

fn report(name: &str, simulated_s: f64, wall_s: f64) {
    println!(
        "{name:<34} {simulated_s:>7.1} simulated s in {:>8.2} ms: {:>8.0}x real time",
        wall_s * 1e3,
        simulated_s / wall_s
    );
}

fn main() {
    // One run per task and α for each of LESO / EESO (alpha-sweep), per controller (tracking).
    let per_task: f64 = TASK_HZ
        .iter()
        .map(|&hz| tracking::duration_s(hz, Length::Full))
        .sum();
    let tuning = Tuning::default();
    for (name, runs) in [
        ("alpha-sweep", 2 * ALPHAS.len()),
        ("tracking", ControllerKind::ALL.len()),
    ] {
        let wall = median_wall(|| {
            black_box(run_named(name, &tuning, 1, Length::Full).expect("experiment runs"));
        });
        report(&format!("experiment {name}"), per_task * runs as f64, wall);
    }

    let loop_s = 60.0;
    let wall = median_wall(|| {
        let mut c = Controller::new(Gains::default_for(ControllerKind::Eeso)).expect("defaults");
        let mut mode = Mode::Trajectory(Trajectory::Sine {
            offset: 0.0,
            amplitude: 40.0,
            hz: 3.0,
        });
        black_box(run(&mut c, &mut mode, &Setup::bench(1, loop_s)).expect("closed loop runs"));
    });
    report("closed loop (plant + EESO-MFFC)", loop_s, wall);
}
