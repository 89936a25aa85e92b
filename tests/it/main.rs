//! The integration tests of `ibvsd`, one module per area, in one crate so
//! that the daemon, OpenCV, ONNX Runtime and iceoryx2 are linked once
//! instead of once per file.
//!
//! Tests of different areas now share a process: anything process-wide
//! (scratch paths, socket paths, iceoryx2 service names) is made unique
//! with the process id *and* a per-call counter or the test's own name.
//! Tests that cannot share a process keep their own crate beside this one:
//! the allocation-counting tests (`*_alloc.rs`: a `#[global_allocator]`
//! counts every thread of the process) and `onnx_library.rs` (it sets
//! `ORT_DYLIB_PATH`, an environment variable, which is process-wide).
//!
//! Run one area with a filter: `cargo test --test it fault::`.

#[path = "../common/mod.rs"]
mod common;

mod bringup;
mod calib;
mod camera;
mod cli;
mod conformance;
mod ctl;
mod daemon;
mod dataset;
mod detect;
mod fault;
mod ibvs;
mod onnx;
mod servo;
mod telemetry;
