//! The one counting allocator of the allocation tests. Mounting this
//! module (`#[path = "common/alloc.rs"] mod counting;`) installs it as the
//! crate's `#[global_allocator]`: it forwards every call to the system
//! allocator and counts allocations (a `realloc` is one), both
//! process-wide and on threads that asked to be counted.
//!
//! Why these tests have crates of their own: a global allocator sees every
//! thread of the process. [`allocations_anywhere`] is exact only while
//! nothing else runs, so a crate that uses it holds a single test;
//! [`allocations_here`] counts only the calling thread and is safe beside
//! other tests, but misses work handed to another thread.
#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The counting allocator.
pub struct Counting;

/// Allocations on every thread since the start.
static ANYWHERE: AtomicUsize = AtomicUsize::new(0);

// Per thread: `const` initialisers and no destructors, so they stay usable
// from the allocator at any point of a thread's life.
thread_local! {
    static COUNT_HERE: Cell<bool> = const { Cell::new(false) };
    static HERE: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    ANYWHERE.fetch_add(1, Ordering::SeqCst);
    if COUNT_HERE.try_with(Cell::get).unwrap_or(false) {
        let _ = HERE.try_with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made on the calling thread while `f` runs.
pub fn allocations_here<T>(f: impl FnOnce() -> T) -> (usize, T) {
    let before = HERE.with(Cell::get);
    COUNT_HERE.with(|c| c.set(true));
    let out = f();
    COUNT_HERE.with(|c| c.set(false));
    (HERE.with(Cell::get) - before, out)
}

/// Allocations made on any thread of the process while `f` runs.
pub fn allocations_anywhere<T>(f: impl FnOnce() -> T) -> (usize, T) {
    let before = ANYWHERE.load(Ordering::SeqCst);
    let out = f();
    (ANYWHERE.load(Ordering::SeqCst) - before, out)
}
