//! 1 kHz path and start-up. The clock of ethercrab's timeouts: ethercrab is built without `std`, so its
//! timers are embassy-time's, and this is their driver (`now` = CLOCK_MONOTONIC in µs). A wake is
//! scheduled only for an executor that needs one: [`PduLink::run`](super::raw::PduLink::run) polls with
//! [`POLL_WAKER`] and looks at every timer itself between waits of at most 1 ms, so for its futures a
//! timer costs no lock, no allocation and no syscall. Any other waker (a test's `block_on`) is woken by
//! the `sead-ecat-timers` thread, started on first use, with a mutex and a heap of its own (never on
//! the loop's path).
//!
//! Why: ethercrab 0.7's `std` timer is an `async_io::Timer` per PDU, registered with async-io's reactor
//! thread: an eventfd write on the loop thread and, on the reactor thread, five syscalls and two
//! allocations every cycle (docs/performance.md).

use core::ptr;
use core::task::{RawWaker, RawWakerVTable, Waker};
use std::sync::{Condvar, Mutex, OnceLock};
use std::time::Duration;

fn poll_clone(data: *const ()) -> RawWaker {
    RawWaker::new(data, &POLL_VTABLE)
}
fn poll_nothing(_: *const ()) {}

/// The vtable [`POLL_WAKER`] is recognised by (a `static`: one address).
static POLL_VTABLE: RawWakerVTable =
    RawWakerVTable::new(poll_clone, poll_nothing, poll_nothing, poll_nothing);

/// The waker of an executor that polls on its own (`PduLink::run`): waking it does nothing, and no
/// timer registers it.
// SAFETY: the vtable's functions ignore the (null) data pointer and do nothing; clone returns the same.
pub static POLL_WAKER: Waker = unsafe { Waker::from_raw(RawWaker::new(ptr::null(), &POLL_VTABLE)) };

/// CLOCK_MONOTONIC (ns): the loop's own clock.
pub use crate::os::now_ns as monotonic_ns;

/// Seconds from 1970 to 2000-01-01, the EtherCAT epoch.
const ETHERCAT_EPOCH_S: u64 = 946_684_800;

/// The wall clock in ns since 2000-01-01 (what a MainDevice gives the DC system time), as ethercrab's
/// `std::ethercat_now`.
pub fn ethercat_now() -> u64 {
    let since_1970 = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    (since_1970.as_nanos() as u64).saturating_sub(ETHERCAT_EPOCH_S * 1_000_000_000)
}

struct SeadTime;

impl embassy_time_driver::Driver for SeadTime {
    fn now(&self) -> u64 {
        // embassy-time's default tick: 1 MHz.
        monotonic_ns() / 1_000
    }

    fn schedule_wake(&self, at: u64, waker: &Waker) {
        if ptr::eq(waker.vtable(), &POLL_VTABLE) {
            return;
        }
        if at <= self.now() {
            waker.wake_by_ref();
            return;
        }
        wakeups().schedule(at, waker);
    }
}

embassy_time_driver::time_driver_impl!(static DRIVER: SeadTime = SeadTime);

/// Wakers due at a time (µs), for executors that sleep until woken.
struct Wakeups {
    due: Mutex<Vec<(u64, Waker)>>,
    changed: Condvar,
}

fn wakeups() -> &'static Wakeups {
    static W: OnceLock<&'static Wakeups> = OnceLock::new();
    W.get_or_init(|| {
        let w: &'static Wakeups = Box::leak(Box::new(Wakeups {
            due: Mutex::new(Vec::new()),
            changed: Condvar::new(),
        }));
        // Without this thread only `POLL_WAKER` executors would see their timeouts; failing to start it
        // is not recoverable for them.
        std::thread::Builder::new()
            .name("sead-ecat-timers".into())
            .spawn(move || w.run())
            .expect("starting the EtherCAT timer thread");
        w
    })
}

impl Wakeups {
    fn schedule(&self, at: u64, waker: &Waker) {
        let mut due = self.due.lock().unwrap_or_else(|e| e.into_inner());
        match due.iter_mut().find(|(_, w)| w.will_wake(waker)) {
            Some(entry) => entry.0 = entry.0.min(at),
            None => due.push((at, waker.clone())),
        }
        self.changed.notify_one();
    }

    fn run(&self) {
        let mut due = self.due.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            let now = SeadTime.now_us();
            let mut i = 0;
            while i < due.len() {
                if due[i].0 <= now {
                    due.swap_remove(i).1.wake();
                } else {
                    i += 1;
                }
            }
            let next = due.iter().map(|(t, _)| *t).min();
            let wait = next.map_or(Duration::from_secs(1), |t| Duration::from_micros(t - now));
            due = self
                .changed
                .wait_timeout(due, wait)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }
}

impl SeadTime {
    fn now_us(&self) -> u64 {
        embassy_time_driver::Driver::now(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::future::Future;
    use core::task::Context;

    #[test]
    fn the_poll_waker_is_recognised_and_a_clone_of_it_too() {
        let w = POLL_WAKER.clone();
        assert!(ptr::eq(w.vtable(), &POLL_VTABLE));
        assert!(!ptr::eq(Waker::noop().vtable(), &POLL_VTABLE));
        // Waking it does nothing (and must not crash).
        w.wake_by_ref();
        w.wake();
    }

    #[test]
    fn ethercrab_timeouts_fire_under_block_on_and_under_the_poll_waker() {
        use embassy_time::{Duration as EDuration, Timer};
        let t0 = monotonic_ns();
        futures_lite::future::block_on(Timer::after(EDuration::from_millis(5)));
        let slept = monotonic_ns() - t0;
        assert!(slept >= 5_000_000, "{slept} ns");
        // Polled by hand: Pending until the time, then Ready, without any wake registered.
        let mut timer = core::pin::pin!(Timer::after(EDuration::from_millis(2)));
        let mut cx = Context::from_waker(&POLL_WAKER);
        let t0 = monotonic_ns();
        while timer.as_mut().poll(&mut cx).is_pending() {
            std::thread::sleep(Duration::from_micros(200));
        }
        assert!(monotonic_ns() - t0 >= 2_000_000);
    }
}
