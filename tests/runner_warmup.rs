//! The runner's warm-up mark is taken once even when an overrun skips the warm-up cycle itself (the
//! benchmark's allocation count and page-fault count start there; skipped, they counted from process start).

use std::sync::atomic::{AtomicU32, Ordering::Relaxed};
use std::time::Duration;

use sead::io::actuator::{ActuatorIo, Axis, DriveCommand, Feedback, LinkReport};
use sead::io::can_actuators::CanActuators;
use sead::rt::channels::Channels;
use sead::rt::cycle::ControlCycle;
use sead::rt::runner::{self, RunFor, WARMUP_CYCLES};
use sead::service::config::Settings;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;
use sead_test_support::inproc::sim_actuators;

/// The simulated actuators, stalling in the first cycle of the 100 before the warm-up one until 2.5 periods
/// past it, so that the runner's next wake skips the warm-up cycle.
struct Stalling {
    inner: CanActuators<SimBus>,
    stalled_at: Option<u64>,
}

const PERIOD_NS: u64 = 1_000_000;

impl ActuatorIo for Stalling {
    fn axes(&self) -> usize {
        self.inner.axes()
    }
    fn begin_cycle(&mut self, now_ns: u64) -> LinkReport {
        let warm_ns = WARMUP_CYCLES * PERIOD_NS;
        if self.stalled_at.is_none() && now_ns + 100 * PERIOD_NS >= warm_ns && now_ns < warm_ns {
            self.stalled_at = Some(now_ns);
            std::thread::sleep(Duration::from_nanos(warm_ns - now_ns + 2_500_000));
        }
        self.inner.begin_cycle(now_ns)
    }
    fn feedback(&self, axis: Axis) -> &Feedback {
        self.inner.feedback(axis)
    }
    fn set_command(&mut self, axis: Axis, command: DriveCommand) {
        self.inner.set_command(axis, command);
    }
    fn end_cycle(&mut self, now_ns: u64) -> LinkReport {
        self.inner.end_cycle(now_ns)
    }
    fn request_release(&mut self) {
        self.inner.request_release();
    }
    fn released(&self) -> bool {
        self.inner.released()
    }
}

#[test]
fn an_overrun_over_the_warm_up_cycle_still_marks_the_warm_up_once() {
    let s = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
    let inner = sim_actuators(&s, FaultsConfig::default());
    let mut c = ControlCycle::new(
        Stalling {
            inner,
            stalled_at: None,
        },
        &s,
    )
    .expect("cycle");
    let ch = Channels::new(64);
    let warmed = AtomicU32::new(0);
    let mut on_warm = || {
        warmed.fetch_add(1, Relaxed);
    };
    runner::run(
        &mut c,
        &ch,
        Duration::from_millis(1),
        RunFor::Cycles(200),
        &mut on_warm,
    );
    assert!(
        c.io().stalled_at.is_some(),
        "the stall came before the warm-up cycle"
    );
    assert!(
        ch.status.missed_periods.load(Relaxed) >= 2,
        "the stall skipped periods"
    );
    assert_eq!(
        warmed.load(Relaxed),
        1,
        "the warm-up mark taken exactly once"
    );
}
