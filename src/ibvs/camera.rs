//! Pinhole intrinsics, pixel ↔ normalized conversion and projection.
//!
//! *Normalized* coordinates here are the IBVS ones, `x = (u − u0)/fx`,
//! `y = (v − v0)/fy` — not the *relative* coordinates `u/W`, `v/H` that the
//! keypoint network outputs (see DESIGN.md, Corners).

use nalgebra::Vector3;

use super::IbvsError;
use crate::keypoints::Pixel;
use crate::kinematics::Pose;

/// Pinhole intrinsics in pixels, continuous pixel convention.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along u (px).
    pub fx: f64,
    /// Focal length along v (px).
    pub fy: f64,
    /// Principal point u (px).
    pub u0: f64,
    /// Principal point v (px).
    pub v0: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
}

impl Intrinsics {
    /// Checked constructor: focal lengths positive, everything finite, size non-zero.
    pub fn new(
        fx: f64,
        fy: f64,
        u0: f64,
        v0: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, IbvsError> {
        for (name, value) in [("fx", fx), ("fy", fy), ("u0", u0), ("v0", v0)] {
            if !value.is_finite() || ((name == "fx" || name == "fy") && value <= 0.0) {
                return Err(IbvsError::BadIntrinsics { name, value });
            }
        }
        if width == 0 || height == 0 {
            return Err(IbvsError::BadIntrinsics {
                name: "width/height",
                value: 0.0,
            });
        }
        Ok(Self {
            fx,
            fy,
            u0,
            v0,
            width,
            height,
        })
    }

    /// The paper's ZED mini, left image at 1280×720 (DESIGN.md).
    pub fn zed_mini_1280x720() -> Self {
        Self {
            fx: 686.015,
            fy: 681.838,
            u0: 617.930,
            v0: 366.566,
            width: 1280,
            height: 720,
        }
    }

    /// The ZED mini intrinsics at the network's 320×180.
    pub fn zed_mini_320x180() -> Self {
        let f = Self::zed_mini_1280x720();
        Self {
            fx: f.fx / 4.0,
            fy: f.fy / 4.0,
            u0: f.u0 / 4.0,
            v0: f.v0 / 4.0,
            width: 320,
            height: 180,
        }
    }

    /// The same camera at another resolution: every parameter is scaled by
    /// the size ratio (u0' = u0·W'/W, plain scaling). In the continuous pixel
    /// convention (pixel i covers [i, i+1)) this is exact: a point at
    /// continuous u lands at u·W'/W. (The reference vectors use the same
    /// rule: 617.93/4 = 154.4825; the "+0.5 / −0.5" correction belongs to
    /// the integer-centre convention, which is not used here.)
    pub fn scaled_to(&self, width: u32, height: u32) -> Result<Self, IbvsError> {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self::new(
            self.fx * sx,
            self.fy * sy,
            self.u0 * sx,
            self.v0 * sy,
            width,
            height,
        )
    }

    /// Pixel → normalized image coordinates.
    #[inline]
    pub fn pixel_to_normalized(&self, p: Pixel) -> [f64; 2] {
        [(p[0] - self.u0) / self.fx, (p[1] - self.v0) / self.fy]
    }

    /// Normalized image coordinates → pixel.
    #[inline]
    pub fn normalized_to_pixel(&self, x: [f64; 2]) -> Pixel {
        [self.u0 + self.fx * x[0], self.v0 + self.fy * x[1]]
    }

    /// Pixel → relative coordinates (u/W, v/H), the CNN's convention.
    #[inline]
    pub fn pixel_to_relative(&self, p: Pixel) -> [f64; 2] {
        [p[0] / f64::from(self.width), p[1] / f64::from(self.height)]
    }

    /// Relative (u/W, v/H) → pixel.
    #[inline]
    pub fn relative_to_pixel(&self, r: [f64; 2]) -> Pixel {
        [r[0] * f64::from(self.width), r[1] * f64::from(self.height)]
    }

    /// Project a point given in the camera frame; `None` when it is not in
    /// front of the camera (z ≤ 0).
    #[inline]
    pub fn project_camera_point(&self, p: &Vector3<f64>) -> Option<Pixel> {
        (p.z > 0.0).then(|| self.normalized_to_pixel([p.x / p.z, p.y / p.z]))
    }

    /// Project a base-frame point seen from a camera at `camera` (camera
    /// pose in the base frame). Returns the pixel and the depth Z.
    pub fn project(&self, camera: &Pose, p_base: &Vector3<f64>) -> Option<(Pixel, f64)> {
        let pc = camera.inverse_transform_point(&(*p_base).into()).coords;
        self.project_camera_point(&pc).map(|px| (px, pc.z))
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
