//! Image-based visual servoing: camera model, interaction matrices,
//! pseudo-inverse, the control laws and the per-cycle [`Controller`].
//!
//! Features are the four corners interleaved `(u1, v1, …, u4, v4)` in
//! pixels (continuous convention), `e = s* − s`, twists `(v; ω)` in camera
//! axes, linear first (DESIGN.md and the reference vectors' conventions).

mod camera;
mod controller;
mod corners;
pub mod interaction;
pub mod law;
pub mod pinv;

pub use camera::{Intrinsics, Plane};
pub use controller::{
    Controller, ControllerConfig, DepthPolicy, FeatureSpace, Gain, Goal, InteractionVariant, Law,
    StepOutput,
};
pub use corners::match_cyclic;
pub use pinv::{Damping, PinvInfo, damped_solve};

use thiserror::Error;

/// What went wrong in an IBVS computation or setting.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum IbvsError {
    /// An intrinsic parameter is invalid.
    #[error("intrinsics: `{name}` = {value} is invalid")]
    BadIntrinsics { name: &'static str, value: f64 },
    /// A depth is not finite and positive.
    #[error("point {point}: depth {value} m must be finite and > 0")]
    BadDepth { point: usize, value: f64 },
    /// A viewing ray does not hit the target plane in front of the camera.
    #[error("point {point}: viewing ray does not meet the target plane in front of the camera")]
    RayMissesPlane { point: usize },
    /// The target plane is degenerate.
    #[error("target plane: normal must be non-zero and everything finite")]
    BadPlane,
    /// An input contains NaN or infinity.
    #[error("{what}[{index}] = {value} is not finite")]
    NonFinite {
        what: &'static str,
        index: usize,
        value: f64,
    },
    /// Mismatched sizes.
    #[error("{what}: expected {expected}, got {got}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// A controller setting is invalid.
    #[error("controller setting `{key}`: {reason}")]
    Config {
        key: &'static str,
        reason: &'static str,
    },
    /// Depth policy `Measured` but no depths were given.
    #[error("depth policy is `measured` but the step got no depths")]
    MissingDepths,
    /// The SVD did not converge.
    #[error("SVD did not converge")]
    SvdFailed,
}

pub(crate) fn check_depth(point: usize, value: f64) -> Result<(), IbvsError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(IbvsError::BadDepth { point, value })
    }
}
