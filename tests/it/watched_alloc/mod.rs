//! A counting allocator for the tests that prove a path allocates nothing. It counts per
//! thread, so tests running side by side in this one crate see only their own threads:
//! [`allocations`] around a call on the test's own thread, or a [`Watch`] on a daemon's
//! estimating thread through its per-run hooks (`daemon::Hooks`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Counts every allocation and reallocation of the thread that makes it.
pub struct Counting;

thread_local! {
    // Const initialisers: reading them never allocates (no lazy initialisation).
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
    static WATCH_BASE: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: during thread teardown the slot may be gone; nothing to count then.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

/// Allocations made so far on the calling thread.
pub fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

/// What the threads a test watches allocated, from each one's [`Watch::start`] to its
/// [`Watch::end`] (a daemon's `Hooks::loop_start` and `Hooks::loop_end`). One `static` per
/// test, so two tests' daemons never count into the same watch.
pub struct Watch {
    started: AtomicUsize,
    ended: AtomicUsize,
    allocated: AtomicUsize,
}

impl Watch {
    /// A watch that has seen no thread.
    pub const fn new() -> Self {
        Self {
            started: AtomicUsize::new(0),
            ended: AtomicUsize::new(0),
            allocated: AtomicUsize::new(0),
        }
    }

    /// Starts counting the calling thread.
    pub fn start(&self) {
        WATCH_BASE.with(|b| b.set(allocations()));
        self.started.fetch_add(1, Ordering::SeqCst);
    }

    /// Ends counting the calling thread (started on it): adds what it allocated since.
    pub fn end(&self) {
        let since = allocations() - WATCH_BASE.with(Cell::get);
        self.allocated.fetch_add(since, Ordering::SeqCst);
        self.ended.fetch_add(1, Ordering::SeqCst);
    }

    /// Threads started so far.
    pub fn started(&self) -> usize {
        self.started.load(Ordering::SeqCst)
    }

    /// Threads ended so far.
    pub fn ended(&self) -> usize {
        self.ended.load(Ordering::SeqCst)
    }

    /// True when some thread was watched and every watched thread has ended.
    pub fn saw_threads_end(&self) -> bool {
        self.started() > 0 && self.ended() == self.started()
    }

    /// What the ended threads allocated between their start and their end.
    pub fn allocated(&self) -> usize {
        self.allocated.load(Ordering::SeqCst)
    }
}

/// The daemon hooks that count a run's estimating thread into the `static` [`Watch`] named
/// (plain `fn` pointers: the closures only name the static).
macro_rules! watched_by {
    ($watch:path) => {
        rodshape::daemon::Hooks {
            loop_start: Some(|| $watch.start()),
            loop_end: Some(|| $watch.end()),
            ..rodshape::daemon::Hooks::default()
        }
    };
}
pub(crate) use watched_by;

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
