//! One conformance suite per hardware seam (DESIGN.md: every seam is a
//! trait with a real and a simulated implementation, and the same tests
//! run against each), instantiated for every implementation this machine
//! can build:
//! - [`clock`]: `Clock` — monotonic, stepped;
//! - [`camera`]: `Camera` — sim, replay, stamp-only, the fault injector
//!   when it injects nothing (and V4L2 where a device exists);
//! - [`joint_bus`]: `JointBus` — Dynamixel on the mock chain, dry run;
//! - [`detector`]: `KeypointDetector` — ONNX (shipped model), quad (both
//!   methods), AprilTag, truth.
//!
//! A suite is a generic function over the trait; each implementation gets
//! one `#[test]` that builds it and runs the suite.

mod camera;
mod clock;
mod detector;
mod joint_bus;
