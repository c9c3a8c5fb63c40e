//! A panic on a thread other than the loop's (here a thread of the test process, as a socket client or the
//! recorder would be): the daemon's panic hook asks the loop for its safe stop and holds the panicking
//! thread until it is done; the drive ends disabled with zero torque, and the daemon ends with an error.
//! Its own test binary: the hook is process-wide. Periods to zero torque / disabled printed (`--nocapture`).

use sead_test_support::failsafe as failsafe_support;

use std::sync::atomic::Ordering::Relaxed;
use std::time::Instant;

use failsafe_support::{Watched, run_app, served_enabled, sim_settings};
use sead::service::app::AppError;
use sead::sim::faults::FaultsConfig;
use sead_test_support::inproc::sim_actuators;

#[test]
fn a_panic_on_another_thread_stops_the_loop_safely_and_ends_the_daemon_with_an_error() {
    let dir = sead_test_support::process::temp_dir("thread-panic");
    let (s, cfg) = sim_settings(&dir);
    let sock = s.socket.path.clone();
    let io = sim_actuators(&s, FaultsConfig::default());
    let (io, log) = Watched::new(io, None);
    let daemon = run_app(io, s, cfg);
    let enabled = served_enabled(&sock, &daemon, 1500);
    assert!(enabled, "enabled and running before the panic");
    let at = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let (at_panic, periods) = (at.clone(), log.clone());
    let elsewhere = std::thread::Builder::new()
        .name("injected".into())
        .spawn(move || {
            at_panic.store(periods.periods.load(Relaxed), Relaxed);
            panic!("injected panic on a non-loop thread")
        })
        .expect("thread");
    let waited = Instant::now();
    assert!(elsewhere.join().is_err(), "that thread panicked");
    let held = waited.elapsed();
    let result = daemon.join().expect("run_with returns");
    let err = result.expect_err("a panic elsewhere is an error too");
    let text = err.to_string();
    println!("daemon error: {text}");
    assert!(matches!(err, AppError::ThreadPanicked(_)), "{err:?}");
    assert!(
        text.contains("thread injected") && text.contains("stopped safely"),
        "{text}"
    );

    let before = at.load(Relaxed);
    assert!(
        log.was_working_before(before, 100),
        "torque before the panic"
    );
    let times = log.stop_times(before);
    println!(
        "panic on another thread after period {before} (1 period = 1 ms of the simulator's clock): zero torque \
         sent +{:?} periods, drive reports torque actual 0 at +{:?}, drive not enabled at +{:?}; the \
         panicking thread was held {held:?} until the stop was done",
        times.zero_torque_sent, times.torque_actual_zero, times.drive_off
    );
    let off = times.drive_off.expect("the drive ended disabled");
    let zero = times.zero_torque_sent.expect("zero torque sent");
    assert!(zero <= off, "{times:?}");
    assert!(
        !log.torque_sent_after(before + off),
        "nothing but zero torque once the drive is off"
    );
    assert!(!sock.exists(), "the socket is removed on the way out");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
