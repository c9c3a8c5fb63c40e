//! (feature `ethercat-tests`, root) `EthercatActuators` over the veth pair of `scripts/ethercat-tests.sh`
//! against `sea-sim ethercat`: built by `service::ethercat` from `config/ethercat.toml`, enabled, then
//! 3000 cycles at 1 kHz counted by a process-wide allocator (every thread, not only the loop's) — zero
//! allocations in the cyclic phase — with the exchange's round trip p50/p99 and the late replies; and
//! the handover to the recovery thread and back (SIGUSR1 to the simulator, `SEAD_ESC_PID`) with no
//! allocation on the loop thread.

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
        .replace("lost_cycles = 2", "lost_cycles = 50")
        // This VM stalls everything for ~100 ms now and then: a stall must not look like a dead sead to
        // the drive here (the shipped 100 ms watchdog is ecat_daemon's SIGKILL test).
        .replace("sm_watchdog_ms = 100", "sm_watchdog_ms = 1000");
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

/// The SubDevice drops out of OP (SIGUSR1 to the script's simulator, `SEAD_ESC_PID`): the loop thread
/// latches the fault, hands the segment to the recovery thread and takes it back at a cycle boundary
/// without allocating (the recovery thread may); then a reset and an enable drive the torque again.
#[test]
fn recovery_handover_allocates_nothing_on_the_loop_thread() {
    let iface = std::env::var("SEAD_ETHERCAT_IFACE").expect("SEAD_ETHERCAT_IFACE");
    let sim: i32 = std::env::var("SEAD_ESC_PID")
        .expect("SEAD_ESC_PID")
        .parse()
        .expect("a PID");
    let text = include_str!("../config/ethercat.toml")
        .replace("iface = \"ecA\"", &format!("iface = \"{iface}\""))
        .replace("lost_cycles = 2", "lost_cycles = 50")
        // This VM stalls everything for ~100 ms now and then: a stall must not look like a dead sead to
        // the drive here (the shipped 100 ms watchdog is ecat_daemon's SIGKILL test).
        .replace("sm_watchdog_ms = 100", "sm_watchdog_ms = 1000");
    let settings = Settings::parse(&text).expect("config/ethercat.toml");
    let BusSettings::Ethercat(e) = &settings.bus else {
        panic!("not an EtherCAT config")
    };
    let mut io =
        sead::service::ethercat::ethercat_actuators(e, &settings, now_ns).expect("drive in OP");
    let start = Instant::now();
    let mut power = Power::On;
    let (mut on_loop, mut faulted_at, mut away_cycles, mut back_at, mut enabled_after) =
        (0u64, None, 0u64, None, 0u64);
    for k in 0..4000u64 {
        if k == 500 {
            nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(sim),
                nix::sys::signal::Signal::SIGUSR1,
            )
            .expect("SIGUSR1 to the simulator");
        }
        let before = ON_LOOP_THREAD.load(Relaxed);
        LOOP_THREAD.with(|c| c.set(true));
        let t = now_ns();
        io.begin_cycle(t);
        let f = *io.feedback(Axis::FIRST);
        if k > 500 && faulted_at.is_none() && f.drive.fault.is_some() {
            faulted_at = Some(k);
        }
        away_cycles += u64::from(io.recovering());
        if faulted_at.is_some() && back_at.is_none() && !io.recovering() && io.recoveries().0 == 1 {
            back_at = Some(k);
        }
        // Once back: reset (repeated until the fault clears), then enable again.
        if back_at.is_some() {
            power = match (f.drive.fault, power) {
                (Some(_), _) => Power::FaultReset,
                (None, Power::FaultReset) => Power::Off,
                (None, _) => Power::On,
            };
        }
        io.set_command(
            Axis::FIRST,
            DriveCommand {
                power,
                torque_nm: if f.drive.torque_enabled { 0.01 } else { 0.0 },
            },
        );
        io.end_cycle(t);
        LOOP_THREAD.with(|c| c.set(false));
        on_loop += ON_LOOP_THREAD.load(Relaxed) - before;
        if back_at.is_some() && f.drive.torque_enabled {
            enabled_after += 1;
        }
        let next = start + Duration::from_millis(k + 1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let (recoveries, failed) = io.recoveries();
    let fault = io.fault();
    drop(io);
    eprintln!(
        "drop out of OP at cycle 500: fault seen at {faulted_at:?}, {away_cycles} cycles with the recovery thread, back at {back_at:?}, {recoveries} recoveries ({failed} failed), {enabled_after} cycles torque-enabled after; {on_loop} allocations on the loop thread; last fault {fault:?}"
    );
    // The signal, the simulator's next wake (≤ 1 ms) and the next frame: a few cycles at most.
    assert!(faulted_at.is_some_and(|k| k <= 510), "{faulted_at:?}");
    assert!(back_at.is_some(), "segment back from recovery");
    assert_eq!(recoveries, 1);
    assert!(
        enabled_after > 1000,
        "{enabled_after} enabled cycles after the recovery"
    );
    assert_eq!(
        on_loop, 0,
        "allocations on the loop thread through the handover"
    );
}
