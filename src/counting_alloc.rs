//! Not on the 1 kHz path (it counts it). The counting global allocator of `sead bench-loop` and of every
//! zero-allocation test and bench (one definition). A binary installs it itself:
//!
//! ```no_run
//! #[global_allocator]
//! static GLOBAL: sead::counting_alloc::Counting = sead::counting_alloc::Counting;
//! ```
//!
//! It counts every allocation and reallocation three ways, one relaxed add each and never allocating:
//! - process-wide, always ([`total`]): what every thread did over a window (`total() - before`);
//! - on the threads marked with [`mark_this_thread`] ([`marked`]): the loop thread among others;
//! - on the calling thread inside [`allocations_in`]: the test harness's own threads allocate whenever
//!   they like.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

/// The allocator: the system's, counted.
pub struct Counting;

static TOTAL: AtomicU64 = AtomicU64::new(0);
static MARKED: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Const-initialised and without Drop, so reading them never allocates.
    static MARK: Cell<bool> = const { Cell::new(false) };
    static IN_WINDOW: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    TOTAL.fetch_add(1, Relaxed);
    if MARK.with(Cell::get) {
        MARKED.fetch_add(1, Relaxed);
        IN_WINDOW.with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting only adds to atomics and
// const thread-locals.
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

/// Allocations and reallocations of the whole process so far.
pub fn total() -> u64 {
    TOTAL.load(Relaxed)
}

/// Allocations and reallocations made so far on threads while they were marked.
pub fn marked() -> u64 {
    MARKED.load(Relaxed)
}

/// From now on (`true`) or no longer, this thread's allocations count in [`marked`].
pub fn mark_this_thread(on: bool) {
    MARK.with(|m| m.set(on));
}

/// Runs `f` and returns how many allocations (including reallocations) this thread made in it.
pub fn allocations_in<R>(f: impl FnOnce() -> R) -> (u64, R) {
    let was = MARK.with(Cell::get);
    let before = IN_WINDOW.with(Cell::get);
    mark_this_thread(true);
    let r = f();
    mark_this_thread(was);
    (IN_WINDOW.with(Cell::get) - before, r)
}

/// Proves the counter is live in this binary (a zero that cannot fail would prove nothing).
pub fn assert_counting() {
    let (n, _) = allocations_in(|| std::hint::black_box(Box::new(1u8)));
    assert_eq!(n, 1, "the counting allocator is not installed");
}
