//! The detector's per-frame path (resize + normalise into the bound input
//! tensor, run, read the bound outputs, plausibility checks) does not touch
//! the Rust heap once the resize tables for a frame size exist. ONNX
//! Runtime's own C++ allocations are not visible here (its arena reuses
//! memory between runs).

#[path = "common/onnx.rs"]
mod onnx_common;

#[path = "common/alloc.rs"]
mod counting;

use counting::allocations_anywhere;
use ibvsd::detect::KeypointDetector;
use ibvsd::detect::onnx::OnnxDetector;
use onnx_common::*;

#[test]
fn detect_does_not_allocate_per_frame() {
    for name in ["kp_valid", "kp_nhwc", "kp_outside"] {
        let (at_load, det) = allocations_anywhere(|| OnnxDetector::load(&config(name)));
        let mut det = det.unwrap();
        assert!(at_load > 0, "the counter sees allocations");
        for (w, h) in [(320, 180), (640, 360)] {
            let frame = random_frame(w, h, 1);
            det.detect(&frame).unwrap(); // builds the resize tables for w x h
            let (n, ()) = allocations_anywhere(|| {
                for _ in 0..10 {
                    std::hint::black_box(det.detect(&frame).unwrap());
                }
            });
            assert_eq!(n, 0, "{name} at {w}x{h}: {n} heap allocations in 10 frames");
        }
    }
}
