//! The one camera model: pinhole intrinsics with optional Brown–Conrady
//! distortion, projection and pixel rays, and the conversions between the
//! three kinds of image coordinates.
//!
//! Pixel convention (DESIGN.md): continuous coordinates, pixel (i, j)
//! covers [i, i+1) × [j, j+1) and its centre is (i + 0.5, j + 0.5). A point
//! (X, Y, Z) in the camera frame (z forward, x right, y down) projects to
//! u = fx·x_d + u0, v = fy·y_d + v0 with (x_d, y_d) the distorted normalised
//! coordinates of (X/Z, Y/Z). The renderer shoots the ray of pixel (i, j)
//! through (i + 0.5, j + 0.5), so a rendered edge sits exactly where this
//! projection puts it.
//!
//! *Normalised* coordinates are the IBVS ones, `x = (u − u0)/fx`,
//! `y = (v − v0)/fy`; *relative* coordinates are `u/W`, `v/H`, what the
//! keypoint network outputs (DESIGN.md, Corners). Keep the two apart.

use nalgebra::{IsometryMatrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::corners::Pixel;

/// A rigid pose (rotation + translation), e.g. the camera in the base frame.
pub type Pose = IsometryMatrix3<f64>;

/// An intrinsic parameter that cannot describe a camera.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("intrinsics: `{name}` = {value} is invalid")]
pub struct IntrinsicsError {
    /// The parameter (`fx`, `fy`, `u0`, `v0`, `width/height`).
    pub name: &'static str,
    /// Its value.
    pub value: f64,
}

/// Pinhole intrinsics in pixels for an image of `width` × `height`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along u (pixels).
    pub fx: f64,
    /// Focal length along v (pixels).
    pub fy: f64,
    /// Principal point u (continuous pixel coordinates).
    pub u0: f64,
    /// Principal point v (continuous pixel coordinates).
    pub v0: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Checked constructor: focal lengths positive, everything finite, size
    /// non-zero.
    pub fn new(
        fx: f64,
        fy: f64,
        u0: f64,
        v0: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, IntrinsicsError> {
        for (name, value) in [("fx", fx), ("fy", fy), ("u0", u0), ("v0", v0)] {
            if !value.is_finite() || ((name == "fx" || name == "fy") && value <= 0.0) {
                return Err(IntrinsicsError { name, value });
            }
        }
        if width == 0 || height == 0 {
            return Err(IntrinsicsError {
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

    /// The paper's ZED mini left camera at 1280×720 (DESIGN.md).
    pub fn zed_mini_720p() -> Self {
        Self {
            fx: 686.015,
            fy: 681.838,
            u0: 617.930,
            v0: 366.566,
            width: 1280,
            height: 720,
        }
    }

    /// The same camera scaled to the network's 320×180.
    pub fn zed_mini_320x180() -> Self {
        Self::zed_mini_720p().scaled(0.25)
    }

    /// Intrinsics of the image resampled by `s` (continuous convention:
    /// every coordinate, including the principal point, scales by `s`).
    pub fn scaled(&self, s: f64) -> Self {
        Self {
            fx: self.fx * s,
            fy: self.fy * s,
            u0: self.u0 * s,
            v0: self.v0 * s,
            width: (f64::from(self.width) * s).round() as u32,
            height: (f64::from(self.height) * s).round() as u32,
        }
    }

    /// The same camera at another resolution: every parameter is scaled by
    /// the size ratio (u0' = u0·W'/W, plain scaling). In the continuous pixel
    /// convention (pixel i covers [i, i+1)) this is exact: a point at
    /// continuous u lands at u·W'/W. (The reference vectors use the same
    /// rule: 617.93/4 = 154.4825; the "+0.5 / −0.5" correction belongs to
    /// the integer-centre convention, which is not used here.)
    pub fn scaled_to(&self, width: u32, height: u32) -> Result<Self, IntrinsicsError> {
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

    /// True when every value is finite and positive where it must be.
    pub fn is_valid(&self) -> bool {
        Self::new(self.fx, self.fy, self.u0, self.v0, self.width, self.height).is_ok()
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

/// Lens distortion in OpenCV's model, acting on normalised coordinates:
/// Brown–Conrady radial (k1, k2, k3) and tangential (p1, p2) terms, and the
/// rational model's denominator (k4, k5, k6; zero for the plain model).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    /// Radial r².
    pub k1: f64,
    /// Radial r⁴.
    pub k2: f64,
    /// Tangential.
    pub p1: f64,
    /// Tangential.
    pub p2: f64,
    /// Radial r⁶.
    pub k3: f64,
    /// Rational denominator r² (0: the plain Brown–Conrady model).
    #[serde(default)]
    pub k4: f64,
    /// Rational denominator r⁴.
    #[serde(default)]
    pub k5: f64,
    /// Rational denominator r⁶.
    #[serde(default)]
    pub k6: f64,
}

impl Distortion {
    /// From coefficients in OpenCV's order (k1, k2, p1, p2[, k3[, k4, k5,
    /// k6]]): missing ones are zero, any beyond the eighth are ignored.
    pub fn from_opencv(coefficients: &[f64]) -> Self {
        let c = |i: usize| coefficients.get(i).copied().unwrap_or(0.0);
        Self {
            k1: c(0),
            k2: c(1),
            p1: c(2),
            p2: c(3),
            k3: c(4),
            k4: c(5),
            k5: c(6),
            k6: c(7),
        }
    }

    /// The plain model's coefficients in OpenCV's order (k1, k2, p1, p2,
    /// k3).
    pub fn to_opencv(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// The radial factor at r²: (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² +
    /// k5 r⁴ + k6 r⁶). Without the rational terms the division is by exactly
    /// 1.0, so the plain model's numbers are unchanged to the bit.
    #[inline]
    fn radial(&self, r2: f64) -> f64 {
        (1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3)))
            / (1.0 + r2 * (self.k4 + r2 * (self.k5 + r2 * self.k6)))
    }

    /// True when all coefficients are zero (pure pinhole).
    pub fn is_zero(&self) -> bool {
        *self == Self::default()
    }

    /// Undistorted → distorted normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = self.radial(r2);
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// Distorted → undistorted normalised coordinates by fixed-point
    /// iteration (converges for the mild distortion of real lenses; the
    /// residual is checked by the tests).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.is_zero() {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let r2 = x * x + y * y;
            let radial = self.radial(r2);
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            let nx = (xd - dx) / radial;
            let ny = (yd - dy) / radial;
            let done = (nx - x).abs() < 1e-14 && (ny - y).abs() < 1e-14;
            (x, y) = (nx, ny);
            if done {
                break;
            }
        }
        (x, y)
    }
}

/// Intrinsics plus distortion: the full pixel ↔ ray mapping.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    /// Pinhole part.
    pub intrinsics: Intrinsics,
    /// Lens distortion (zero for a pinhole).
    #[serde(default)]
    pub distortion: Distortion,
}

impl CameraModel {
    /// A pinhole model without distortion.
    pub fn pinhole(intrinsics: Intrinsics) -> Self {
        Self {
            intrinsics,
            distortion: Distortion::default(),
        }
    }

    /// Project a camera-frame point to continuous pixel coordinates; `None`
    /// when it is not in front of the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<[f64; 2]> {
        if p.z.is_nan() || p.z <= 1e-9 {
            return None;
        }
        let (xd, yd) = self.distortion.distort(p.x / p.z, p.y / p.z);
        let k = &self.intrinsics;
        Some([k.fx * xd + k.u0, k.fy * yd + k.v0])
    }

    /// The model of the same camera and lens at another resolution (a
    /// resize of the image: distortion acts on normalised coordinates and is
    /// unchanged).
    pub fn scaled_to(&self, width: u32, height: u32) -> Result<Self, IntrinsicsError> {
        Ok(Self {
            intrinsics: self.intrinsics.scaled_to(width, height)?,
            distortion: self.distortion,
        })
    }

    /// Where an ideal pinhole camera with the same intrinsics sees what this
    /// lens shows at continuous pixel (u, v).
    pub fn undistort_pixel(&self, u: f64, v: f64) -> Pixel {
        let r = self.pixel_ray(u, v);
        self.intrinsics.normalized_to_pixel([r.x, r.y])
    }

    /// Normalised ray (x, y, 1) in the camera frame through continuous pixel
    /// position (u, v).
    pub fn pixel_ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let k = &self.intrinsics;
        let (x, y) = self
            .distortion
            .undistort((u - k.u0) / k.fx, (v - k.v0) / k.fy);
        Vector3::new(x, y, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort() {
        let d = Distortion {
            k1: -0.17,
            k2: 0.03,
            p1: 0.001,
            p2: -0.0007,
            k3: -0.002,
            ..Default::default()
        };
        for i in -10..=10 {
            for j in -6..=6 {
                let (x, y) = (i as f64 * 0.09, j as f64 * 0.09);
                let (xd, yd) = d.distort(x, y);
                let (ux, uy) = d.undistort(xd, yd);
                assert!((ux - x).abs() < 1e-10 && (uy - y).abs() < 1e-10, "{x},{y}");
            }
        }
    }

    #[test]
    fn pixel_ray_and_project_round_trip() {
        let m = CameraModel {
            intrinsics: Intrinsics::zed_mini_320x180(),
            distortion: Distortion {
                k1: -0.1,
                ..Default::default()
            },
        };
        let r = m.pixel_ray(10.5, 170.25);
        let p = m.project(&(r * 0.3)).unwrap();
        assert!((p[0] - 10.5).abs() < 1e-9 && (p[1] - 170.25).abs() < 1e-9);
        assert!(m.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn the_rational_model_inverts_too_and_reduces_to_the_plain_one() {
        let plain = Distortion::from_opencv(&[-0.3, 0.08, 0.001, -0.0007]);
        let rational = Distortion::from_opencv(&[-0.3, 0.08, 0.001, -0.0007, 0.0, 0.1, 0.0, 0.0]);
        assert_eq!(plain.to_opencv(), [-0.3, 0.08, 0.001, -0.0007, 0.0]);
        for i in -8..=8 {
            for j in -5..=5 {
                let (x, y) = (f64::from(i) * 0.08, f64::from(j) * 0.08);
                let (xd, yd) = rational.distort(x, y);
                let (ux, uy) = rational.undistort(xd, yd);
                assert!((ux - x).abs() < 1e-9 && (uy - y).abs() < 1e-9, "{x},{y}");
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (-0.3 + r2 * 0.08);
                assert_eq!(
                    plain.distort(x, y).0,
                    x * radial + 2.0 * 0.001 * x * y - 0.0007 * (r2 + 2.0 * x * x)
                );
            }
        }
    }
}
