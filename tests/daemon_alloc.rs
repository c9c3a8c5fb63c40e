//! The 1 kHz path allocates nothing after start-up: a counting global allocator (this test binary's own)
//! watches thousands of cycles of the real cycle and the real loop on the in-process simulated SEA.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::time::Duration;

use sead::rt::channels::Channels;
use sead::rt::channels::Envelope;
use sead::rt::cycle::ControlCycle;
use sead::rt::os;
use sead::rt::runner::{self, RunFor};
use sead::service::config::Settings;
use sead::service::protocol::{Command, Target};
use sead::service::simulated::sim_params;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static COUNTING: AtomicBool = AtomicBool::new(false);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Relaxed) {
            ALLOCATIONS.fetch_add(1, Relaxed);
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Relaxed) {
            ALLOCATIONS.fetch_add(1, Relaxed);
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn cycle() -> (ControlCycle<SimBus>, Channels) {
    let s = Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml");
    let bus = SimBus::new(&sim_params(&s, 1, FaultsConfig::default())).expect("sim");
    (
        ControlCycle::new(bus, &s, os::now_ns).expect("cycle"),
        Channels::new(256),
    )
}

/// One test, so that no other test thread allocates while this one counts.
#[test]
fn the_loop_allocates_nothing_after_start_up() {
    let (mut c, ch) = cycle();
    for k in 0..1000 {
        c.step(k * 1_000_000, false, &ch);
        while ch.telemetry.pop().is_some() {}
    }
    COUNTING.store(true, Relaxed);
    for k in 1000..11_000 {
        if k == 5000 {
            // Commands cross the queue and are applied without allocating either.
            ch.commands
                .push(Envelope {
                    id: 1,
                    command: Command::Track(Target::Setpoint(15.0)),
                })
                .expect("queue");
        }
        let s = c.step(k * 1_000_000, false, &ch);
        assert!(s.cmd_nm.is_finite());
        // The telemetry queue fills and drops here: dropping must not allocate either.
    }
    COUNTING.store(false, Relaxed);
    assert_eq!(ALLOCATIONS.load(Relaxed), 0, "allocations in 10 000 cycles");
    assert!(ch.acks.pop().is_some_and(|a| a.result.is_ok()));

    // The real loop (sleep on the absolute grid, histograms, telemetry, safe stop) likewise.
    let (mut c, ch) = cycle();
    let mut start_counting = || COUNTING.store(true, Relaxed);
    let report = runner::run(
        &mut c,
        &ch,
        Duration::from_millis(1),
        RunFor::Cycles(1500),
        &mut start_counting,
    );
    COUNTING.store(false, Relaxed);
    assert_eq!(
        ALLOCATIONS.load(Relaxed),
        0,
        "allocations in the running loop"
    );
    assert!(report.stopped_safely, "{report:?}");
    assert!(report.cycles >= 2500);
    assert!(
        ch.status.telemetry_dropped.load(Relaxed) > 0,
        "nobody drained telemetry: drops are counted"
    );
    assert_eq!(ch.status.wake_latency.count(), ch.status.compute.count());
}
