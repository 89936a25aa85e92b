//! Corner undistortion for the detectors: the IBVS law assumes a pinhole
//! camera, so when `camera.intrinsics.distortion` is configured the four
//! detected corners (not the whole image: four points cost nothing, a
//! remap of every frame would cost milliseconds) are mapped to where an
//! ideal pinhole camera with the same fx, fy, u0, v0 would see them.

use ibvs_core::camera::CameraModel;

use crate::camera::Frame;
use crate::detect::{DetectError, Detection, KeypointDetector};

/// The configured lens as the one camera model (intrinsics at the
/// calibration resolution, OpenCV-order distortion up to the rational
/// model's eight coefficients); `None` when no distortion is configured.
pub fn lens_from_config(k: &crate::config::Intrinsics) -> Option<CameraModel> {
    k.distortion.as_ref().map(|_| k.camera_model())
}

/// A detector whose corners are undistorted (see the module docs).
pub struct UndistortingDetector {
    inner: Box<dyn KeypointDetector>,
    /// The lens at its calibration resolution.
    lens: CameraModel,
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
    pub fn new(inner: Box<dyn KeypointDetector>, lens: CameraModel) -> Self {
        Self { inner, lens }
    }
}

impl KeypointDetector for UndistortingDetector {
    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, DetectError> {
        let Some(mut d) = self.inner.detect(frame)? else {
            return Ok(None);
        };
        // The frame is a resize of the calibration image.
        let lens = self
            .lens
            .scaled_to(frame.width, frame.height)
            .map_err(|e| DetectError::Input {
                detector: self.inner.name().to_owned(),
                reason: format!("{}x{} frame: {e}", frame.width, frame.height),
            })?;
        for c in &mut d.corners {
            *c = lens.undistort_pixel(c[0], c[1]);
        }
        Ok(Some(d))
    }

    fn name(&self) -> &str {
        self.inner.name()
    }
}

#[cfg(test)]
mod tests {
    use ibvs_core::camera::{Distortion, Intrinsics};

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
        let lens = CameraModel {
            intrinsics: Intrinsics::new(686.0, 682.0, 618.0, 366.0, 1280, 720).unwrap(),
            distortion: Distortion::from_opencv(&[-0.3, 0.08, 0.001, -0.0007]),
        };
        // Pinhole corners at the detector's 320×180, and where the lens
        // puts them.
        let (fx, fy, u0, v0) = (686.0 / 4.0, 682.0 / 4.0, 618.0 / 4.0, 366.0 / 4.0);
        let pinhole = [[40.0, 30.0], [280.0, 35.0], [275.0, 150.0], [45.0, 160.0]];
        let distorted = pinhole.map(|[u, v]| {
            let (x, y) = lens.distortion.distort((u - u0) / fx, (v - v0) / fy);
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
    fn undistorted_pixels_scale_with_the_frame() {
        let lens = CameraModel {
            intrinsics: Intrinsics::new(686.0, 682.0, 618.0, 366.0, 1280, 720).unwrap(),
            distortion: Distortion::from_opencv(&[-0.17, 0.03, 0.001, -0.0007, -0.002]),
        };
        // At a quarter of the resolution the same physical point maps to a
        // quarter of the pixel coordinates.
        let full = lens.undistort_pixel(100.0, 80.0);
        let quarter = lens
            .scaled_to(320, 180)
            .unwrap()
            .undistort_pixel(25.0, 20.0);
        assert!((full[0] / 4.0 - quarter[0]).abs() < 1e-9);
        assert!((full[1] / 4.0 - quarter[1]).abs() < 1e-9);
    }
}
