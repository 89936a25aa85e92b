//! Corner undistortion for the detectors: the IBVS law assumes a pinhole
//! camera, so when `camera.intrinsics.distortion` is configured the four
//! detected corners (not the whole image: four points cost nothing, a
//! remap of every frame would cost milliseconds) are mapped to where an
//! ideal pinhole camera with the same fx, fy, u0, v0 would see them.

use crate::camera::Frame;
use crate::detect::{DetectError, Detection, KeypointDetector};

/// Intrinsics at the calibration resolution plus OpenCV-order distortion
/// (k1, k2, p1, p2[, k3[, k4, k5, k6]]).
#[derive(Debug, Clone, PartialEq)]
pub struct LensModel {
    /// fx, fy, u0, v0 at `size`, px.
    pub k: [f64; 4],
    /// Calibration resolution.
    pub size: [u32; 2],
    /// Eight coefficients (missing ones zero).
    pub d: [f64; 8],
}

impl LensModel {
    /// From the config; `None` when no distortion is configured.
    pub fn from_config(k: &crate::config::Intrinsics) -> Option<Self> {
        let dist = k.distortion.as_ref()?;
        let mut d = [0.0; 8];
        for (o, v) in d.iter_mut().zip(dist) {
            *o = *v;
        }
        Some(Self {
            k: [k.fx, k.fy, k.u0, k.v0],
            size: [k.width, k.height],
            d,
        })
    }

    /// Undistorted → distorted normalised coordinates (OpenCV's model).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.d;
        let r2 = x * x + y * y;
        let radial =
            (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Distorted → undistorted normalised coordinates: fixed-point
    /// iteration as OpenCV's undistortPoints does, to 1e-12.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.d;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..100 {
            let r2 = x * x + y * y;
            let icdist =
                (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))) / (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)));
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            let (nx, ny) = ((xd - dx) * icdist, (yd - dy) * icdist);
            let done = (nx - x).abs() < 1e-12 && (ny - y).abs() < 1e-12;
            (x, y) = (nx, ny);
            if done {
                break;
            }
        }
        (x, y)
    }

    /// A distorted pixel of an image of `width × height` (a resize of the
    /// calibration image) → the pinhole pixel, same resolution.
    pub fn undistort_pixel(&self, u: f64, v: f64, width: u32, height: u32) -> [f64; 2] {
        let sx = f64::from(width) / f64::from(self.size[0]);
        let sy = f64::from(height) / f64::from(self.size[1]);
        let [fx, fy, u0, v0] = [
            self.k[0] * sx,
            self.k[1] * sy,
            self.k[2] * sx,
            self.k[3] * sy,
        ];
        let (x, y) = self.undistort((u - u0) / fx, (v - v0) / fy);
        [fx * x + u0, fy * y + v0]
    }
}

/// A detector whose corners are undistorted (see the module docs).
pub struct UndistortingDetector {
    inner: Box<dyn KeypointDetector>,
    lens: LensModel,
}

impl std::fmt::Debug for UndistortingDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UndistortingDetector")
            .field("inner", &self.inner.name())
            .field("lens", &self.lens)
            .finish()
    }
}

impl UndistortingDetector {
    /// Wrap `inner`.
    pub fn new(inner: Box<dyn KeypointDetector>, lens: LensModel) -> Self {
        Self { inner, lens }
    }
}

impl KeypointDetector for UndistortingDetector {
    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, DetectError> {
        Ok(self.inner.detect(frame)?.map(|mut d| {
            for c in &mut d.corners {
                let [u, v] = self
                    .lens
                    .undistort_pixel(c[0], c[1], frame.width, frame.height);
                *c = [u, v];
            }
            d
        }))
    }

    fn name(&self) -> &str {
        self.inner.name()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reports fixed corners, as a detector on a distorted image would.
    struct Fixed([[f64; 2]; 4]);

    impl KeypointDetector for Fixed {
        fn detect(&mut self, _: &Frame) -> Result<Option<Detection>, DetectError> {
            Ok(Some(Detection {
                corners: self.0,
                scores: [1.0; 4],
            }))
        }
        fn name(&self) -> &str {
            "fixed"
        }
    }

    #[test]
    fn wrapper_maps_distorted_detections_to_pinhole_pixels() {
        let lens = LensModel {
            k: [686.0, 682.0, 618.0, 366.0],
            size: [1280, 720],
            d: [-0.3, 0.08, 0.001, -0.0007, 0.0, 0.0, 0.0, 0.0],
        };
        // Pinhole corners at the detector's 320×180, and where the lens
        // puts them.
        let (fx, fy, u0, v0) = (686.0 / 4.0, 682.0 / 4.0, 618.0 / 4.0, 366.0 / 4.0);
        let pinhole = [[40.0, 30.0], [280.0, 35.0], [275.0, 150.0], [45.0, 160.0]];
        let distorted = pinhole.map(|[u, v]| {
            let (x, y) = lens.distort((u - u0) / fx, (v - v0) / fy);
            [fx * x + u0, fy * y + v0]
        });
        assert!(
            (distorted[0][0] - pinhole[0][0]).abs() > 1.0,
            "the lens matters here"
        );
        let mut d = UndistortingDetector::new(Box::new(Fixed(distorted)), lens);
        let out = d.detect(&Frame::new(320, 180)).unwrap().unwrap();
        for (o, p) in out.corners.iter().zip(&pinhole) {
            assert!(
                (o[0] - p[0]).abs() < 1e-6 && (o[1] - p[1]).abs() < 1e-6,
                "{o:?} vs {p:?}"
            );
        }
        assert_eq!(d.name(), "fixed");
    }

    #[test]
    fn undistort_inverts_distort_and_matches_the_renderer() {
        let lens = LensModel {
            k: [686.0, 682.0, 618.0, 366.0],
            size: [1280, 720],
            d: [-0.17, 0.03, 0.001, -0.0007, -0.002, 0.0, 0.0, 0.0],
        };
        let sim = ibvs_sim::render::Distortion {
            k1: -0.17,
            k2: 0.03,
            p1: 0.001,
            p2: -0.0007,
            k3: -0.002,
        };
        for i in -8..=8 {
            for j in -5..=5 {
                let (x, y) = (f64::from(i) * 0.1, f64::from(j) * 0.1);
                let (xd, yd) = lens.distort(x, y);
                assert_eq!((xd, yd), sim.distort(x, y));
                let (ux, uy) = lens.undistort(xd, yd);
                assert!((ux - x).abs() < 1e-9 && (uy - y).abs() < 1e-9);
            }
        }
        // At a quarter of the resolution the same physical point maps to a
        // quarter of the pixel coordinates.
        let full = lens.undistort_pixel(100.0, 80.0, 1280, 720);
        let quarter = lens.undistort_pixel(25.0, 20.0, 320, 180);
        assert!((full[0] / 4.0 - quarter[0]).abs() < 1e-9);
        assert!((full[1] / 4.0 - quarter[1]).abs() < 1e-9);
    }
}
