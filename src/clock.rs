//! Time for the control loop: the clocks live in the bottom crate
//! ([`ibvs_core::time`]), shared with the simulator, so that in a
//! simulated run the mock servo chain, its bus watchdog and the sim camera
//! read the very clock the control loop advances.

pub use ibvs_core::time::{Clock, MonotonicClock, StepClock, TimeSource};
