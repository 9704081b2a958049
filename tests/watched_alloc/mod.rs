//! A counting allocator that counts only on threads marked with `watch_this_thread`
//! (the daemon's estimating thread, through `daemon::ESTIMATOR_LOOP_START`), for the
//! tests that prove a path allocates nothing. One per test binary: `mod watched_alloc;`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Counts allocations on watched threads.
pub struct Counting;

thread_local! {
    static IS_WATCHED: Cell<bool> = const { Cell::new(false) };
    // A const initialiser: reading it never allocates (no lazy initialisation).
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// Allocations made on watched threads.
pub static WATCHED: AtomicUsize = AtomicUsize::new(0);
/// Set when a thread was marked.
pub static WATCHED_STARTED: AtomicBool = AtomicBool::new(false);

fn count() {
    // `try_with`: during thread teardown the slot may be gone; nothing to count then.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
    if IS_WATCHED.try_with(|w| w.get()).unwrap_or(false) {
        WATCHED.fetch_add(1, Ordering::SeqCst);
    }
}

/// Allocations made so far on the calling thread.
#[allow(dead_code)] // not every test binary that includes this module counts its own thread
pub fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

/// Marks the calling thread: its allocations count from now on.
pub fn watch_this_thread() {
    IS_WATCHED.with(|w| w.set(true));
    WATCHED_STARTED.store(true, Ordering::SeqCst);
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;
