//! The camera as the controller sees it: the bottom crate's pinhole
//! [`Intrinsics`] (pixel ↔ normalized conversion and projection), and the
//! target's [`Plane`] for plane-depth policies.
//!
//! *Normalized* coordinates here are the IBVS ones, `x = (u − u0)/fx`,
//! `y = (v − v0)/fy` — not the *relative* coordinates `u/W`, `v/H` that the
//! keypoint network outputs (see DESIGN.md, Corners).

use nalgebra::Vector3;

use super::IbvsError;
use crate::kinematics::Pose;

pub use ibvs_core::camera::Intrinsics;

impl From<ibvs_core::camera::IntrinsicsError> for IbvsError {
    fn from(e: ibvs_core::camera::IntrinsicsError) -> Self {
        IbvsError::BadIntrinsics {
            name: e.name,
            value: e.value,
        }
    }
}

/// A plane `n · p = offset` in the base frame (unit normal `n`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    normal: Vector3<f64>,
    offset: f64,
}

impl Plane {
    /// Plane through `offset·n` with normal `n` (normalized here; must be non-zero).
    pub fn new(normal: Vector3<f64>, offset: f64) -> Result<Self, IbvsError> {
        let len = normal.norm();
        if !(len.is_finite() && len > 1e-12 && offset.is_finite()) {
            return Err(IbvsError::BadPlane);
        }
        Ok(Self {
            normal: normal / len,
            offset: offset / len,
        })
    }

    /// The table plane z = `height` of the base frame.
    pub fn horizontal(height: f64) -> Self {
        Self {
            normal: Vector3::z(),
            offset: height,
        }
    }

    /// Unit normal.
    pub fn normal(&self) -> &Vector3<f64> {
        &self.normal
    }

    /// Signed offset along the normal.
    pub fn offset(&self) -> f64 {
        self.offset
    }

    /// Depth Z (camera-frame z) of the plane point seen at normalized image
    /// position `x` from a camera at `camera`: the viewing ray `Rc·(x, y, 1)`
    /// from the camera origin hits the plane at parameter t = Z.
    pub fn depth_along(&self, camera: &Pose, x: [f64; 2]) -> Option<f64> {
        let dir = camera.rotation * Vector3::new(x[0], x[1], 1.0);
        let den = self.normal.dot(&dir);
        let t = (self.offset - self.normal.dot(&camera.translation.vector)) / den;
        (t.is_finite() && t > 0.0).then_some(t)
    }
}
