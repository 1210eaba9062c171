//! A counting global allocator, for the tests that show the real-time path
//! allocates nothing. Counting is armed per thread, so tests running side by side
//! each count only their own control thread's allocations. A test binary installs
//! it with
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: drivers::alloc_count::Counting = drivers::alloc_count::Counting;
//! ```
//!
//! and wraps the code under test in [`counting`]`(true)` … [`counting`]`(false)`, reading
//! [`allocs`] before and after (or calls [`allocations`]). Without it installed
//! nothing is counted, and [`assert_counting`] says so.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The allocator: the system's, counting allocations and reallocations made on a
/// thread while it is armed.
pub struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

/// Start (`true`) or stop counting this thread's allocations.
pub fn counting(on: bool) {
    ARMED.with(|a| a.set(on));
}

/// Allocations counted on this thread so far.
pub fn allocs() -> u64 {
    ALLOCS.with(Cell::get)
}

/// Allocations on this thread while `f` runs.
pub fn allocations(f: impl FnOnce()) -> u64 {
    let before = allocs();
    counting(true);
    f();
    counting(false);
    allocs() - before
}

/// Panics unless the counter counts: one allocation, armed, is one. A test that
/// finds zero allocations calls this too, so that zero cannot come from an
/// allocator that was never installed.
pub fn assert_counting() {
    let n = allocations(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert_eq!(n, 1, "the counting allocator is not installed (#[global_allocator])");
}

fn count() {
    if ARMED.with(Cell::get) {
        ALLOCS.with(|c| c.set(c.get() + 1));
    }
}

// SAFETY: every call is passed to the system allocator unchanged; counting touches
// only thread-local cells of plain integers, which allocate nothing.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        // SAFETY: the caller's contract, passed on.
        unsafe { System.realloc(p, l, n) }
    }
}
