//! A global allocator that counts allocations, for the tests that check a path allocates
//! nothing. Include with `mod alloc_counter;` in a test binary of its own.
//!
//! The count is per thread: the test harness's own threads allocate now and then (its main
//! thread waits on the test thread and reports on it), and on a busy machine that once landed
//! inside a measured window (4 allocations in can_alloc under load). A test thread sees only
//! what it allocated itself.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    // Const-initialised and without a destructor: reading it never allocates, so the
    // allocator may use it.
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    // (try_with: a thread being torn down has no slot left; it is not measuring.)
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Allocations (and reallocations) so far on the calling thread.
pub fn allocations() -> usize {
    ALLOCS.with(Cell::get)
}
