//! (feature `ethercat-tests`, root) `EthercatActuators` over the veth pair of `scripts/ethercat-tests.sh`
//! against `sea-sim ethercat`: built by `service::ethercat` from `config/ethercat.toml`, enabled, then
//! 3000 cycles at 1 kHz counted by a process-wide allocator (every thread, not only the loop's) — zero
//! allocations in the cyclic phase — with the exchange's round trip p50/p99 and the late replies.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::{Duration, Instant};

use sead::io::actuator::{ActuatorIo, Axis, DriveCommand, Power};
use sead::service::config::{BusSettings, Settings};

struct Counting;
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static ON_LOOP_THREAD: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Const-initialised and without Drop, so reading it never allocates.
    static LOOP_THREAD: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    ALLOCATIONS.fetch_add(1, Relaxed);
    if LOOP_THREAD.with(std::cell::Cell::get) {
        ON_LOOP_THREAD.fetch_add(1, Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[test]
fn cyclic_exchange_allocates_nothing_process_wide() {
    let iface = std::env::var("SEAD_ETHERCAT_IFACE").expect("SEAD_ETHERCAT_IFACE");
    let text = include_str!("../config/ethercat.toml")
        .replace("iface = \"ecA\"", &format!("iface = \"{iface}\""))
        // This VM is shared and not real-time: tolerate a few late frames in a row.
        .replace("lost_cycles = 2", "lost_cycles = 10");
    let settings = Settings::parse(&text).expect("config/ethercat.toml");
    let BusSettings::Ethercat(e) = &settings.bus else {
        panic!("not an EtherCAT config")
    };
    let mut io =
        sead::service::ethercat::ethercat_actuators(e, &settings, now_ns).expect("drive in OP");
    let warm = 500u64;
    let counted = 3000u64;
    let mut rtt = Vec::with_capacity(counted as usize);
    let start = Instant::now();
    let mut before = 0;
    let mut enabled_cycles = 0u64;
    for k in 0..warm + counted {
        if k == warm {
            before = ALLOCATIONS.load(Relaxed);
            LOOP_THREAD.with(|c| c.set(true));
        }
        let t = now_ns();
        io.begin_cycle(t);
        let f = *io.feedback(Axis::FIRST);
        io.set_command(
            Axis::FIRST,
            DriveCommand {
                power: Power::On,
                torque_nm: if f.drive.torque_enabled { 0.01 } else { 0.0 },
            },
        );
        io.end_cycle(t);
        if k >= warm {
            // Within capacity: no allocation.
            rtt.push(io.last_round_trip_ns());
            enabled_cycles += u64::from(f.drive.torque_enabled);
        }
        let next = start + Duration::from_millis(k + 1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    LOOP_THREAD.with(|c| c.set(false));
    let allocations = ALLOCATIONS.load(Relaxed) - before;
    let on_loop = ON_LOOP_THREAD.load(Relaxed);
    let last = *io.feedback(Axis::FIRST);
    let fault = io.fault();
    let frames = io.frame_stats();
    let stats = io.stats();
    drop(io);
    rtt.sort_unstable();
    let p = |q: f64| rtt[((rtt.len() - 1) as f64 * q) as usize] / 1000;
    eprintln!(
        "EtherCAT cycle over veth: {counted} cycles, round trip p50 {} µs, p99 {} µs, max {} µs; {allocations} allocations process-wide, {on_loop} of them on the loop thread; {} frames lost, {} late replies dropped; {enabled_cycles} cycles torque-enabled; last {:?} fault {fault:?}",
        p(0.5),
        p(0.99),
        rtt[rtt.len() - 1] / 1000,
        stats.lost,
        frames.unmatched,
        last.drive,
    );
    // Nothing allocates in the cyclic phase, on any thread: ethercrab is built without its `std` timer
    // (async-io's reactor thread), its timeouts run on sead's `io::ethercat::clock`.
    assert_eq!(
        on_loop, 0,
        "allocations on the loop thread in the cyclic phase"
    );
    assert_eq!(
        allocations, 0,
        "allocations process-wide in the cyclic phase"
    );
    assert!(enabled_cycles > counted * 9 / 10, "{enabled_cycles}");
}
