//! The per-sample hot path allocates nothing: a counting global allocator sees
//! zero allocations across many estimates, for every scheme and every effect.
//! It counts per thread, so the test harness's own threads do not count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use glam::DVec3;
use rodshape::{BaseWrench, Estimator, Profile, Rod, Scheme};

struct Counting;

thread_local! {
    // A const initialiser: reading it never allocates (no lazy initialisation).
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: during thread teardown the slot may be gone; nothing to count then.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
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

#[test]
fn estimate_allocates_nothing() {
    let plain = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let everything = plain
        .clone()
        .with_stiffness(
            Profile::Stations(vec![1.4, 0.7]),
            Profile::Stations(vec![2.0, 1.0, 0.5]),
            Profile::Uniform(1.0),
        )
        .unwrap()
        .with_intrinsic(
            Profile::Uniform(0.1),
            Profile::Stations(vec![0.0, 1.0]),
            Profile::Uniform(0.0),
        )
        .unwrap()
        .with_gravity(0.1, DVec3::new(0.0, 0.0, -9.81))
        .unwrap();
    let wrenches = [
        BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]),
        BaseWrench::ZERO,
        BaseWrench::from_array([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]), // rejected, also without allocating
    ];
    for rod in [&plain, &everything] {
        for scheme in Scheme::ALL {
            let mut est = Estimator::new(rod, scheme, 64).unwrap();
            let mut shape = est.new_shape();
            let before = allocations();
            let mut ok = 0;
            for i in 0..1000 {
                ok += est.estimate(&wrenches[i % 3], &mut shape).is_ok() as usize;
            }
            let after = allocations();
            assert_eq!(ok, 667);
            assert_eq!(
                after - before,
                0,
                "{scheme}: {} allocations in 1000 estimates",
                after - before
            );
        }
    }
    // The counter does count: building an estimator allocates.
    let before = allocations();
    let est = Estimator::new(&plain, Scheme::Rk4, 8).unwrap();
    let _shape = est.new_shape();
    assert!(allocations() > before);
}
