//! The bottom crate of the workspace: what both the daemon (`ibvsd`) and
//! its simulator (`ibvs-sim`) need, written once.
//!
//! - [`time`]: the one notion of time ([`time::TimeSource`], the control
//!   loop's [`time::Clock`]) with a real monotonic and a stepped clock, so
//!   that in lockstep the motor model, the bus watchdog, the camera
//!   exposure and the feature age all read the same stepped time.
//! - [`camera`]: the one camera model: pinhole [`camera::Intrinsics`],
//!   Brown–Conrady [`camera::Distortion`], projection and pixel rays, the
//!   pixel ↔ normalised ↔ relative conversions.
//! - [`corners`]: [`corners::Pixel`] and the contract's corner order.
//! - [`ipc`]: iceoryx2 node and service set-up shared by every service.
//!
//! What is deliberately *not* here: the mock servo chain keeps its own
//! Dynamixel control table and protocol codec (sim/src/servos), apart from
//! the daemon's driver (src/servo), so that the mock is an independent
//! oracle of the driver rather than the driver's own code agreeing with
//! itself.

pub mod camera;
pub mod corners;
pub mod ipc;
pub mod time;
