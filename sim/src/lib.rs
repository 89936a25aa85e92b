//! `ibvs-sim`: everything that stands in for the physical world when `ibvsd`
//! runs without hardware.
//!
//! The crate deliberately does not depend on `ibvsd`: the daemon depends on
//! it (for `ibvsd run --sim`), so the world is described here in plain
//! physical terms (servo ticks, camera poses as 4×4 matrices, seconds) and the
//! robot model stays in the daemon.
//!
//! Simulated time is one thing. Every simulated part reads the same
//! [`TimeSource`]; in lockstep the daemon's stepped clock implements it, so
//! the motor model, the bus watchdog and the camera exposure all advance
//! together, exactly one control period per cycle.

pub use ibvs_core::time::{StepClock, SystemMonotonic, TimeSource};
pub mod arm_service;
pub mod camera_fault;
pub mod fault;
pub mod render;
pub mod servos;
