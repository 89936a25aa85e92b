//! The camera model (pinhole intrinsics, Brown–Conrady distortion,
//! projection and pixel rays) is the bottom crate's, shared with the
//! daemon's controller and calibration: [`ibvs_core::camera`].

pub use ibvs_core::camera::{CameraModel, Distortion, Intrinsics};
