//! A panic on the RT thread (injected by the test's `Watched` actuators in the middle of a cycle, while the
//! embedded simulator's drive is enabled and producing torque): zero torque and power off go out on the
//! same actuators, the drive ends disabled, status shows `loop-panic` instead of a frozen "enabled", the
//! loop refuses commands, and the daemon ends with an error (the `sead` binary exits non-zero on it).
//! The periods from the panic to zero torque and to the disabled drive are printed (`--nocapture`).

use sead_test_support::failsafe as failsafe_support;
use sead_test_support::process::temp_dir;

use std::sync::Arc;

use failsafe_support::{Watched, run_app, served_enabled, sim_settings};
use sead::io::actuator::{ActuatorIo, Axis, DriveCommand, Power};
use sead::rt::channels::Channels;
use sead::rt::command::Command;
use sead::rt::cycle::ControlCycle;
use sead::rt::runner::{self, RunFor};
use sead::rt::supervisor::Fault;
use sead::service::app::{self, AppError};
use sead::service::server::{Peer, Shared};
use sead::sim::faults::FaultsConfig;
use sead_test_support::inproc::sim_actuators;

const PANIC_AT: u64 = 1500;

#[test]
fn rt_thread_panic_stops_the_drive_and_status_says_so() {
    let dir = temp_dir("rtpanic-loop");
    let (s, _) = sim_settings(&dir);
    let io = sim_actuators(&s, FaultsConfig::default());
    let (io, log) = Watched::new(io, Some(PANIC_AT));
    let mut cycle = ControlCycle::new(io, &s).expect("cycle");
    let ch = Arc::new(Channels::new(s.telemetry.queue_len));
    let loop_ch = ch.clone();
    let period = s.cycle.period;
    // The loop thread's own name, as in the daemon (the daemon's panic hook, if another test of this
    // binary installed one, knows it for the loop's).
    let (report, mut cycle) = std::thread::Builder::new()
        .name(app::RT_THREAD.into())
        .spawn(move || {
            let r = runner::run(
                &mut cycle,
                &loop_ch,
                period,
                RunFor::Cycles(10_000),
                &mut || {},
            );
            (r, cycle)
        })
        .expect("loop thread")
        .join()
        .expect("the runner catches the panic");
    // Watch the simulated drive a little longer (powered off, zero torque) to see its torque reach zero.
    let io = cycle.io_mut();
    let t0 = log.periods.load(std::sync::atomic::Ordering::Relaxed) * 1_000_000;
    for n in 1..=20 {
        let t = t0 + n * 1_000_000;
        io.begin_cycle(t);
        io.set_command(
            Axis::FIRST,
            DriveCommand {
                power: Power::Off,
                torque_nm: 0.0,
            },
        );
        io.end_cycle(t);
    }

    let p = report.panic.clone().expect("the report carries the panic");
    assert!(p.message.contains("injected panic"), "{p:?}");
    assert!(p.at_cycle + 1 >= PANIC_AT, "{p:?}");
    assert!(!p.io_panicked);
    assert!(
        log.was_working_before(PANIC_AT, 100),
        "the drive was enabled and producing torque before the panic"
    );
    let t = log.stop_times(PANIC_AT);
    println!(
        "RT-thread panic in period {PANIC_AT} (1 period = 1 ms of the simulator's clock): zero torque sent \
         +{:?} periods, drive reports torque actual 0 at +{:?}, drive not enabled (no torque, not in \
         Operation Enabled) at +{:?}; runner: drive off after {:?}",
        t.zero_torque_sent, t.torque_actual_zero, t.drive_off, p.drive_off_after
    );
    assert_eq!(
        t.zero_torque_sent,
        Some(0),
        "zero torque in the panicking period"
    );
    assert!(t.drive_off.is_some_and(|n| n <= 10), "{t:?}");
    assert!(t.torque_actual_zero.is_some_and(|n| n <= 20), "{t:?}");
    assert_eq!(p.drive_off_after, t.drive_off.map(|n| n as u32));
    assert!(report.stopped_safely);
    assert!(
        !log.torque_sent_after(PANIC_AT),
        "nothing but zero torque after the panic"
    );

    // Not a frozen "enabled": the loop's status block says what happened, and commands are refused.
    let snap = ch.status.snapshot();
    assert_eq!(snap.state, "fault");
    assert_eq!(snap.fault, Some(Fault::LoopPanic));
    assert_eq!(snap.command_nm, 0.0);
    let shared = Shared::new(ch.clone(), s.first().limits, s.socket.clone(), false);
    let st = shared.status();
    assert_eq!(
        (st.state.as_str(), st.fault.as_deref()),
        ("fault", Some("loop-panic"))
    );
    assert!(
        shared
            .submit(Peer::LOCAL, Command::Enable)
            .is_err_and(|e| e.contains("stopped")),
        "an enable after the panic is refused"
    );
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

#[test]
fn the_daemon_ends_with_an_error_after_an_rt_thread_panic() {
    let dir = temp_dir("rtpanic-app");
    let (s, cfg) = sim_settings(&dir);
    let sock = s.socket.path.clone();
    let io = sim_actuators(&s, FaultsConfig::default());
    // Late enough that the status below has seen the drive enabled.
    let panic_at = 4000;
    let (io, log) = Watched::new(io, Some(panic_at));
    let daemon = run_app(io, s, cfg);
    let enabled = served_enabled(&sock, &daemon, 0);
    assert!(enabled, "status served, enabled, before the panic");
    let result = daemon.join().expect("run_with returns");
    let err = result.expect_err("a panic of the loop is an error");
    let text = err.to_string();
    println!("daemon error: {text}");
    assert!(matches!(err, AppError::CyclePanicked { .. }), "{err:?}");
    for part in [
        "control loop panicked",
        "injected panic",
        "test-support/src/failsafe.rs",
        "zero torque and power off",
    ] {
        assert!(text.contains(part), "{part:?} missing in: {text}");
    }
    let times = log.stop_times(panic_at);
    assert_eq!(times.zero_torque_sent, Some(0), "{times:?}");
    assert!(times.drive_off.is_some(), "{times:?}");
    assert!(!sock.exists(), "the socket is removed on the way out");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
