//! Camera intrinsics and hand-eye calibration on the simulator.

mod hand_eye;
mod intrinsics;
