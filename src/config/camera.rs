//! `[camera]`: where frames come from and the pinhole model that maps them
//! to normalized coordinates.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::check::{Check, ensure, in_range, positive};

/// Frame source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraSource {
    /// Render the scene from the mock arm's true pose (`ibvs-sim`).
    Sim,
    /// A V4L2 device (the ZED mini is a UVC camera).
    V4l2,
    /// Frames recorded earlier, from `camera.replay_path`.
    Replay,
}

/// Pixel format requested from a V4L2 device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PixelFormat {
    /// Packed YUV 4:2:2 (uncompressed; the ZED mini's native format).
    Yuyv,
    /// Motion JPEG (less USB bandwidth, costs a decode).
    Mjpeg,
}

/// Crop applied to each delivered frame before detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Crop {
    /// Use the whole frame.
    None,
    /// Keep the left half: the left image of a side-by-side stereo frame
    /// (ZED mini delivers 2560×720 = two 1280×720 images).
    LeftHalf,
}

/// `[camera]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Frame source: "sim" (default), "v4l2" or "replay".
    pub source: CameraSource,
    /// V4L2 device node. Default "/dev/video0". Used only by "v4l2".
    pub device: PathBuf,
    /// Directory of recorded frames; required when source = "replay".
    /// Default absent.
    pub replay_path: Option<PathBuf>,
    /// Width in pixels of the frames the source delivers (before the crop).
    /// Default 1280. For "sim" the renderer's output size.
    pub width: u32,
    /// Height in pixels of the delivered frames. Default 720.
    pub height: u32,
    /// V4L2 pixel format: "yuyv" (default) or "mjpeg".
    pub pixel_format: PixelFormat,
    /// "none" (default) or "left-half" (ZED side-by-side stereo).
    pub crop: Crop,
    /// Requested frames per second. Default 30.
    pub frame_rate: u32,
    /// A grab that takes longer than this many milliseconds is a camera
    /// fault (features then age out). Default 500.
    pub timeout_ms: u32,
    /// After repeated grab failures (a stalled or vanished device) the
    /// camera is closed and reopened, first after this many milliseconds,
    /// then with the wait doubled after each failed attempt. The loop holds
    /// meanwhile. Default 100.
    pub reopen_backoff_ms: u32,
    /// Longest wait between two reopen attempts, ms (≥ reopen_backoff_ms).
    /// Default 2000.
    pub reopen_backoff_max_ms: u32,
    /// Pinhole intrinsics. Default: the paper's ZED mini left camera at
    /// 1280×720.
    pub intrinsics: Intrinsics,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            source: CameraSource::Sim,
            device: PathBuf::from("/dev/video0"),
            replay_path: None,
            width: 1280,
            height: 720,
            pixel_format: PixelFormat::Yuyv,
            crop: Crop::None,
            frame_rate: 30,
            timeout_ms: 500,
            reopen_backoff_ms: 100,
            reopen_backoff_max_ms: 2000,
            intrinsics: Intrinsics::default(),
        }
    }
}

/// `[camera.intrinsics]`: pinhole parameters in pixels (continuous
/// convention: the centre of pixel (i, j) is (i + 0.5, j + 0.5)) at the
/// resolution `width × height` they were calibrated at. Other resolutions
/// scale them (see [`Intrinsics::scaled_to`]). If the table is given, all
/// of fx, fy, u0, v0, width and height must be: mixing a calibration with
/// defaults would be silently wrong.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Focal length along u, pixels. Default 686.015 (ZED mini).
    pub fx: f64,
    /// Focal length along v, pixels. Default 681.838.
    pub fy: f64,
    /// Principal point u, pixels. Default 617.930.
    pub u0: f64,
    /// Principal point v, pixels. Default 366.566.
    pub v0: f64,
    /// Width of the calibration resolution, pixels. Default 1280.
    pub width: u32,
    /// Height of the calibration resolution, pixels. Default 720.
    pub height: u32,
    /// Distortion coefficients in OpenCV order (k1, k2, p1, p2[, k3[, k4,
    /// k5, k6]]): 4, 5 or 8 values. Absent (default): no distortion.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<Vec<f64>>,
}

impl Default for Intrinsics {
    fn default() -> Self {
        Intrinsics {
            fx: 686.015,
            fy: 681.838,
            u0: 617.930,
            v0: 366.566,
            width: 1280,
            height: 720,
            distortion: None,
        }
    }
}

impl Intrinsics {
    /// The same camera seen at `width × height` (a resize of the whole
    /// calibration image). In the continuous pixel convention a resize
    /// scales coordinates exactly: u' = u · width / self.width.
    pub fn scaled_to(&self, width: u32, height: u32) -> Intrinsics {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Intrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            u0: self.u0 * sx,
            v0: self.v0 * sy,
            width,
            height,
            distortion: self.distortion.clone(),
        }
    }

    /// The pinhole part as the one camera model's intrinsics.
    pub fn pinhole(&self) -> ibvs_core::camera::Intrinsics {
        ibvs_core::camera::Intrinsics {
            fx: self.fx,
            fy: self.fy,
            u0: self.u0,
            v0: self.v0,
            width: self.width,
            height: self.height,
        }
    }

    /// Pinhole part and lens together (no distortion when none is given).
    pub fn camera_model(&self) -> ibvs_core::camera::CameraModel {
        ibvs_core::camera::CameraModel {
            intrinsics: self.pinhole(),
            distortion: self
                .distortion
                .as_deref()
                .map(ibvs_core::camera::Distortion::from_opencv)
                .unwrap_or_default(),
        }
    }
}

impl CameraConfig {
    /// Size of the image the detector sees: the delivered size after the
    /// crop.
    pub fn image_size(&self) -> [u32; 2] {
        match self.crop {
            Crop::None => [self.width, self.height],
            Crop::LeftHalf => [self.width / 2, self.height],
        }
    }

    pub(crate) fn validate(&self) -> Check {
        in_range("camera.width", self.width, 1, 16384)?;
        in_range("camera.height", self.height, 1, 16384)?;
        if self.crop == Crop::LeftHalf {
            ensure(self.width.is_multiple_of(2), "camera.width", || {
                format!(
                    "crop = \"left-half\" needs an even width, got {}",
                    self.width
                )
            })?;
        }
        in_range("camera.frame_rate", self.frame_rate, 1, 1000)?;
        in_range("camera.timeout_ms", self.timeout_ms, 1, 60_000)?;
        in_range(
            "camera.reopen_backoff_ms",
            self.reopen_backoff_ms,
            1,
            600_000,
        )?;
        ensure(
            self.reopen_backoff_max_ms >= self.reopen_backoff_ms
                && self.reopen_backoff_max_ms <= 600_000,
            "camera.reopen_backoff_max_ms",
            || {
                format!(
                    "must be in [camera.reopen_backoff_ms = {}, 600000] ms, got {}",
                    self.reopen_backoff_ms, self.reopen_backoff_max_ms
                )
            },
        )?;
        match self.source {
            CameraSource::V4l2 => {
                ensure(!self.device.as_os_str().is_empty(), "camera.device", || {
                    "source = \"v4l2\" needs a device node".into()
                })?
            }
            CameraSource::Replay => ensure(
                self.replay_path
                    .as_ref()
                    .is_some_and(|p| !p.as_os_str().is_empty()),
                "camera.replay_path",
                || "source = \"replay\" needs replay_path (the recording directory)".into(),
            )?,
            CameraSource::Sim => {}
        }
        let k = &self.intrinsics;
        in_range("camera.intrinsics.width", k.width, 1, 16384)?;
        in_range("camera.intrinsics.height", k.height, 1, 16384)?;
        positive("camera.intrinsics.fx", k.fx, "pixels")?;
        positive("camera.intrinsics.fy", k.fy, "pixels")?;
        in_range("camera.intrinsics.u0", k.u0, 0.0, f64::from(k.width))?;
        in_range("camera.intrinsics.v0", k.v0, 0.0, f64::from(k.height))?;
        if let Some(d) = &k.distortion {
            ensure(
                matches!(d.len(), 4 | 5 | 8),
                "camera.intrinsics.distortion",
                || {
                    format!(
                        "needs 4, 5 or 8 coefficients (OpenCV order), got {}",
                        d.len()
                    )
                },
            )?;
        }
        // The detector's image must be a resize of the calibration image:
        // same aspect ratio (1 % slack for odd sizes such as 640×361). A
        // mismatch is almost always a forgotten crop of a stereo frame.
        let [w, h] = self.image_size();
        let image_aspect = f64::from(w) / f64::from(h);
        let calib_aspect = f64::from(k.width) / f64::from(k.height);
        ensure(
            (image_aspect / calib_aspect - 1.0).abs() <= 0.01,
            "camera.intrinsics",
            || {
                format!(
                    "intrinsics are for {}×{} (aspect {calib_aspect:.3}) but the image after \
                     the crop is {w}×{h} (aspect {image_aspect:.3}); fix camera.width/height, \
                     camera.crop or the intrinsics' width/height",
                    k.width, k.height
                )
            },
        )
    }
}
