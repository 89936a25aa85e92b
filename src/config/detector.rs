//! `[detector]`: which keypoint detector turns frames into corners.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::camera::CameraSource;
use super::check::{Check, ensure, in_range};

/// Detector implementation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DetectorKind {
    /// Exact projected corners from the simulator (sim only): tests control
    /// apart from perception.
    Truth,
    /// Classical quadrilateral finder (Canny edges + polygon fit).
    Quad,
    /// An AprilTag on the target.
    Apriltag,
    /// The paper's CNN keypoint model through ONNX Runtime.
    Onnx,
}

/// Method of the quad detector (`detector.quad_method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QuadMethod {
    /// Region candidates, polygon fit, sub-pixel line refinement.
    Robust,
    /// The paper's auto-labeller: extreme edge points of line families
    /// (assumes the bag's edges are the only edges in view).
    ExtremeLines,
}

/// `[detector]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// "truth" (default, sim only), "quad", "apriltag" or "onnx".
    pub kind: DetectorKind,
    /// With kind = "quad": "robust" (default) or "extreme-lines".
    pub quad_method: QuadMethod,
    /// ONNX model file for kind = "onnx". Relative paths are relative to
    /// the working directory. Default absent: the installed model
    /// (/var/lib/ibvsd/models/keypoints.onnx), else the shipped one beside
    /// the binary.
    pub model: Option<PathBuf>,
    /// Intra-op threads for inference; 0 (default) lets the runtime choose.
    /// The inference pool runs at normal priority, never SCHED_FIFO.
    pub threads: u16,
    /// Path of `libonnxruntime.so`. Absent (default): the `ORT_DYLIB_PATH`
    /// environment variable is used.
    pub ort_library: Option<PathBuf>,
    /// Ask ONNX Runtime for the CUDA execution provider (needs the
    /// onnxruntime-gpu library). Default false.
    pub use_cuda: bool,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            kind: DetectorKind::Truth,
            quad_method: QuadMethod::Robust,
            model: None,
            threads: 0,
            ort_library: None,
            use_cuda: false,
        }
    }
}

impl DetectorConfig {
    pub(crate) fn validate(&self, camera: CameraSource) -> Check {
        in_range("detector.threads", self.threads, 0, 256)?;
        match self.kind {
            // Unset: the installed or the shipped model (model_lookup).
            DetectorKind::Onnx => ensure(
                self.model
                    .as_ref()
                    .is_none_or(|p| !p.as_os_str().is_empty()),
                "detector.model",
                || {
                    "must be a path to an .onnx file (omit the key for the installed or shipped model)".into()
                },
            )?,
            DetectorKind::Truth => ensure(camera == CameraSource::Sim, "detector.kind", || {
                "\"truth\" exists only in the simulator: it needs camera.source = \"sim\"".into()
            })?,
            DetectorKind::Quad | DetectorKind::Apriltag => {}
        }
        if let Some(p) = &self.ort_library {
            ensure(!p.as_os_str().is_empty(), "detector.ort_library", || {
                "must be a path (omit the key to use ORT_DYLIB_PATH)".into()
            })?;
        }
        Ok(())
    }
}
