//! (feature `ethercat-tests`, root) `EthercatActuators` over the veth pair of `scripts/ethercat-tests.sh`
//! against `sea-sim ethercat`: built by `service::ethercat` from `config/ethercat.toml`, enabled, then
//! 3000 cycles at 1 kHz counted by a process-wide allocator (every thread, not only the loop's) — zero
//! allocations in the cyclic phase — with the exchange's round trip p50/p99 and the late replies; and
//! the handover to the recovery thread and back (SIGUSR1 to the simulator, `SEAD_ESC_PID`) with no
//! allocation on the loop thread. The same for six drives on one segment (`config/exo-ethercat.toml`
//! against the script's `sea-sim ethercat --axes 6`, `SEAD_ETHERCAT6_IFACE` / `SEAD_ESC6_PID`): one
//! exchange per cycle for all six, and one drive leaving OP faults every axis, the segment recovers and
//! all six enable again.

use std::time::{Duration, Instant};

use sead::io::actuator::{ActuatorIo, Axis, DriveCommand, Power};
use sead::service::config::{BusSettings, Settings};
use sead_test_support::alloc;

#[global_allocator]
static GLOBAL: alloc::Counting = alloc::Counting;

fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// A shipped config on the script's interface (`iface_var`), tolerant of this shared VM's stalls.
fn settings(config: &str, iface_var: &str) -> Settings {
    let iface = std::env::var(iface_var).unwrap_or_else(|_| panic!("{iface_var}"));
    let text = config
        .replace("iface = \"ecA\"", &format!("iface = \"{iface}\""))
        // This VM is shared and not real-time: tolerate a few late frames in a row.
        .replace("lost_cycles = 2", "lost_cycles = 50")
        // This VM stalls everything for ~100 ms now and then: a stall must not look like a dead sead to
        // the drive here (the shipped 100 ms watchdog is ecat_daemon's SIGKILL test).
        .replace("sm_watchdog_ms = 100", "sm_watchdog_ms = 1000");
    Settings::parse(&text).expect("config")
}

fn actuators(settings: &Settings) -> sead::io::ethercat::EthercatActuators {
    let BusSettings::Ethercat(e) = &settings.bus else {
        panic!("not an EtherCAT config")
    };
    sead::service::ethercat::ethercat_actuators(e, settings, now_ns).expect("drives in OP")
}

fn axes(n: usize) -> impl Iterator<Item = Axis> {
    (0..n).filter_map(Axis::new)
}

/// Enable every axis and run `warm + counted` cycles at 1 kHz, counting allocations over the last
/// `counted`; asserts none, on any thread, and every axis torque-enabled nearly throughout.
fn cyclic_allocates_nothing(settings: &Settings, what: &str) {
    let mut io = actuators(settings);
    let n = io.axes();
    assert_eq!(n, settings.axes.len());
    let warm = 500u64;
    let counted = 3000u64;
    let mut rtt = Vec::with_capacity(counted as usize);
    let start = Instant::now();
    let (mut before, mut before_loop) = (0, 0);
    let mut enabled_cycles = [0u64; 8];
    for k in 0..warm + counted {
        if k == warm {
            before = alloc::total();
            before_loop = alloc::marked();
            alloc::mark_this_thread(true);
        }
        let t = now_ns();
        io.begin_cycle(t);
        for a in axes(n) {
            let f = *io.feedback(a);
            io.set_command(
                a,
                DriveCommand {
                    power: Power::On,
                    torque_nm: if f.drive.torque_enabled { 0.01 } else { 0.0 },
                },
            );
            if k >= warm {
                enabled_cycles[a.index()] += u64::from(f.drive.torque_enabled);
            }
        }
        io.end_cycle(t);
        if k >= warm {
            // Within capacity: no allocation.
            rtt.push(io.last_round_trip_ns());
        }
        let next = start + Duration::from_millis(k + 1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    alloc::mark_this_thread(false);
    let allocations = alloc::total() - before;
    let on_loop = alloc::marked() - before_loop;
    let last = *io.feedback(Axis::FIRST);
    let faults: Vec<_> = axes(n).map(|a| io.axis_fault(a)).collect();
    let frames = io.frame_stats();
    let stats = io.stats();
    drop(io);
    rtt.sort_unstable();
    let p = |q: f64| rtt[((rtt.len() - 1) as f64 * q) as usize] / 1000;
    eprintln!(
        "EtherCAT cycle over veth, {what}: {counted} cycles, round trip p50 {} µs, p99 {} µs, max {} µs; {allocations} allocations process-wide, {on_loop} of them on the loop thread; {} frames lost, {} wrong working counters, {} late replies dropped; cycles torque-enabled per axis {:?}; axis 0 last {:?}, faults {faults:?}",
        p(0.5),
        p(0.99),
        rtt[rtt.len() - 1] / 1000,
        stats.lost,
        stats.wrong_wkc,
        frames.unmatched,
        &enabled_cycles[..n],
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
    for (k, e) in enabled_cycles[..n].iter().enumerate() {
        assert!(*e > counted * 9 / 10, "axis {k}: {e} cycles enabled");
    }
}

#[test]
fn cyclic_exchange_allocates_nothing_process_wide() {
    let s = settings(
        include_str!("../config/ethercat.toml"),
        "SEAD_ETHERCAT_IFACE",
    );
    cyclic_allocates_nothing(&s, "one drive");
}

#[test]
fn six_drives_one_exchange_allocate_nothing_process_wide() {
    let s = settings(
        include_str!("../config/exo-ethercat.toml"),
        "SEAD_ETHERCAT6_IFACE",
    );
    assert_eq!(s.axes.len(), 6);
    cyclic_allocates_nothing(&s, "six drives");
}

/// A SubDevice drops out of OP (SIGUSR1 to the script's simulator, `pid_var`; the six-axis one takes
/// its third axis out): the loop thread latches the fault on every axis (the one out of OP its own, the
/// others the short working counter and then the segment away), hands the segment to the recovery thread
/// and takes it back at a cycle boundary without allocating (the recovery thread may); then a reset and
/// an enable drive the torque of every axis again.
fn recovery_handover(settings: &Settings, pid_var: &str, what: &str) {
    let sim: i32 = std::env::var(pid_var)
        .unwrap_or_else(|_| panic!("{pid_var}"))
        .parse()
        .expect("a PID");
    let mut io = actuators(settings);
    let n = io.axes();
    let start = Instant::now();
    let mut power = [Power::On; 8];
    let (mut on_loop, mut away_cycles, mut back_at) = (0u64, 0u64, None);
    let mut faulted_at = [None::<u64>; 8];
    let mut enabled_after = [0u64; 8];
    for k in 0..4000u64 {
        if k == 500 {
            nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(sim),
                nix::sys::signal::Signal::SIGUSR1,
            )
            .expect("SIGUSR1 to the simulator");
        }
        let before = alloc::marked();
        alloc::mark_this_thread(true);
        let t = now_ns();
        io.begin_cycle(t);
        away_cycles += u64::from(io.recovering());
        if faulted_at[..n].iter().all(Option::is_some)
            && back_at.is_none()
            && !io.recovering()
            && io.recoveries().0 == 1
        {
            back_at = Some(k);
        }
        for a in axes(n) {
            let i = a.index();
            let f = *io.feedback(a);
            if k > 500 && faulted_at[i].is_none() && f.drive.fault.is_some() {
                faulted_at[i] = Some(k);
            }
            // Once back: reset (repeated until the fault clears), then enable again.
            if back_at.is_some() {
                power[i] = match (f.drive.fault, power[i]) {
                    (Some(_), _) => Power::FaultReset,
                    (None, Power::FaultReset) => Power::Off,
                    (None, _) => Power::On,
                };
            }
            io.set_command(
                a,
                DriveCommand {
                    power: power[i],
                    torque_nm: if f.drive.torque_enabled { 0.01 } else { 0.0 },
                },
            );
            if back_at.is_some() && f.drive.torque_enabled {
                enabled_after[i] += 1;
            }
        }
        io.end_cycle(t);
        alloc::mark_this_thread(false);
        on_loop += alloc::marked() - before;
        let next = start + Duration::from_millis(k + 1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let (recoveries, failed) = io.recoveries();
    let faults: Vec<_> = axes(n).map(|a| io.axis_fault(a)).collect();
    drop(io);
    eprintln!(
        "{what}: drop out of OP at cycle 500: fault seen per axis at {:?}, {away_cycles} cycles with the recovery thread, back at {back_at:?}, {recoveries} recoveries ({failed} failed), cycles torque-enabled after per axis {:?}; {on_loop} allocations on the loop thread; last faults {faults:?}",
        &faulted_at[..n],
        &enabled_after[..n]
    );
    // The signal, the simulator's next wake (≤ 1 ms) and the next frame: a few cycles at most, on every
    // axis.
    for (i, f) in faulted_at[..n].iter().enumerate() {
        assert!(f.is_some_and(|k| k <= 510), "axis {i}: {f:?}");
    }
    assert!(back_at.is_some(), "segment back from recovery");
    assert_eq!(recoveries, 1);
    for (i, e) in enabled_after[..n].iter().enumerate() {
        assert!(*e > 1000, "axis {i}: {e} enabled cycles after the recovery");
    }
    assert_eq!(
        on_loop, 0,
        "allocations on the loop thread through the handover"
    );
}

#[test]
fn recovery_handover_allocates_nothing_on_the_loop_thread() {
    let s = settings(
        include_str!("../config/ethercat.toml"),
        "SEAD_ETHERCAT_IFACE",
    );
    recovery_handover(&s, "SEAD_ESC_PID", "one drive");
}

#[test]
fn six_drives_one_out_of_op_fault_every_axis_and_recover() {
    let s = settings(
        include_str!("../config/exo-ethercat.toml"),
        "SEAD_ETHERCAT6_IFACE",
    );
    recovery_handover(&s, "SEAD_ESC6_PID", "six drives");
}
