//! Pinhole camera with optional Brown–Conrady distortion.
//!
//! Pixel convention (DESIGN.md): continuous coordinates, pixel (i, j)
//! covers [i, i+1) × [j, j+1) and its centre is (i + 0.5, j + 0.5). A point
//! (X, Y, Z) in the camera frame (z forward, x right, y down) projects to
//! u = fx·x_d + u0, v = fy·y_d + v0 with (x_d, y_d) the distorted normalised
//! coordinates of (X/Z, Y/Z). The renderer shoots the ray of pixel (i, j)
//! through (i + 0.5, j + 0.5), so a rendered edge sits exactly where this
//! projection puts it.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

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

    /// True when every value is finite and positive where it must be.
    pub fn is_valid(&self) -> bool {
        self.fx.is_finite()
            && self.fy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.u0.is_finite()
            && self.v0.is_finite()
            && self.width > 0
            && self.height > 0
    }
}

/// Brown–Conrady lens distortion (OpenCV's k1, k2, p1, p2, k3), acting on
/// normalised coordinates.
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
}

impl Distortion {
    /// True when all coefficients are zero (pure pinhole).
    pub fn is_zero(&self) -> bool {
        *self == Self::default()
    }

    /// Undistorted → distorted normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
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
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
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
}
