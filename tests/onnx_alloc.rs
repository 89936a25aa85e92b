//! The detector's per-frame path (resize + normalise into the bound input
//! tensor, run, read the bound outputs, plausibility checks) does not touch
//! the Rust heap once the resize tables for a frame size exist. ONNX
//! Runtime's own C++ allocations are not visible here (its arena reuses
//! memory between runs).

mod onnx_common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use ibvsd::detect::KeypointDetector;
use ibvsd::detect::onnx::OnnxDetector;
use onnx_common::*;

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn detect_does_not_allocate_per_frame() {
    for name in ["kp_valid", "kp_nhwc", "kp_outside"] {
        let at_load = ALLOCS.load(Ordering::SeqCst);
        let mut det = OnnxDetector::load(&config(name)).unwrap();
        assert!(
            ALLOCS.load(Ordering::SeqCst) > at_load,
            "the counter sees allocations"
        );
        for (w, h) in [(320, 180), (640, 360)] {
            let frame = random_frame(w, h, 1);
            det.detect(&frame).unwrap(); // builds the resize tables for w x h
            let before = ALLOCS.load(Ordering::SeqCst);
            for _ in 0..10 {
                std::hint::black_box(det.detect(&frame).unwrap());
            }
            let n = ALLOCS.load(Ordering::SeqCst) - before;
            assert_eq!(n, 0, "{name} at {w}x{h}: {n} heap allocations in 10 frames");
        }
    }
}
