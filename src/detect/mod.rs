//! Keypoint detectors behind one trait: the ONNX CNN (the paper's method),
//! the Canny quadrilateral (the paper's auto-labeller), AprilTags (the
//! paper's validation set-up) and, in simulation only, ground truth.

use crate::camera::Frame;
use crate::keypoints::{N_CORNERS, Pixel};

/// What a detector found in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// TL, TR, BR, BL in pixels of the frame given (continuous convention).
    pub corners: [Pixel; N_CORNERS],
    /// Per-corner confidence in [0, 1]; 1 when the detector gives none.
    pub scores: [f32; N_CORNERS],
}

/// Why a detector failed (as opposed to "ran fine, target not found").
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The model or detector could not be loaded.
    #[error("detector {detector}: cannot load: {reason}")]
    Load {
        /// Detector kind or model path.
        detector: String,
        /// What went wrong.
        reason: String,
    },
    /// The frame does not fit what the detector needs.
    #[error("detector {detector}: bad input: {reason}")]
    Input {
        /// Detector kind.
        detector: String,
        /// What was wrong.
        reason: String,
    },
    /// Inference itself failed.
    #[error("detector {detector}: inference failed: {reason}")]
    Inference {
        /// Detector kind.
        detector: String,
        /// What went wrong.
        reason: String,
    },
}

/// Finds the four ordered corners of the target in a frame.
pub trait KeypointDetector: Send {
    /// `Ok(None)` means the detector ran and the target is not (reliably)
    /// in view; the controller then holds.
    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, DetectError>;

    /// Detector kind for logs and telemetry.
    fn name(&self) -> &str;
}
pub mod apriltag;
pub mod faulty;
pub mod model_lookup;
pub mod onnx;
pub mod quad;
pub mod truth;

pub use faulty::{DetectorFaults, FaultyDetector};
