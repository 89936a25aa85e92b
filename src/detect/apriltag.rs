//! AprilTag keypoints: the centres of four tag36h11 tags, as in the paper's
//! validation set-up, found with the reference AprilTag 3 library
//! (Debian's `libapriltag-dev`, through the `apriltag` crate).
//!
//! The four centres are the "corners" of the target, ordered TL, TR, BR, BL
//! by image position ([`order_corners`]), not by tag id: the id only decides
//! which tags belong to the target. All four must be seen, else the target
//! is not found.

use std::collections::HashMap;

use super::{DetectError, Detection, KeypointDetector};
use crate::camera::Frame;
use crate::keypoints::{N_CORNERS, Pixel, order_corners};

// Debian splits AprilTag 3.3 in two: `image_u8_*` (used by the `apriltag`
// crate's `Image`) live in libapriltag-utils, which apriltag.pc does not
// list, so link it explicitly.
#[link(name = "apriltag-utils")]
unsafe extern "C" {}

/// Parameters of [`AprilTagDetector`].
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct AprilTagConfig {
    /// tag36h11 ids of the four target tags.
    pub ids: [u32; N_CORNERS],
    /// Most bit errors corrected when decoding (the library's
    /// `bits_corrected`; 0–2 is sensible for 36h11).
    pub max_hamming: u32,
    /// Quad detection on an image decimated by this factor (1 = full size;
    /// the network's 320×180 images are small already).
    pub decimation: f32,
    /// Gaussian blur sigma applied before segmentation (0 = none).
    pub sigma: f32,
    /// Snap quad edges to strong gradients.
    pub refine_edges: bool,
    /// Smallest accepted decision margin (the library's confidence).
    pub min_margin: f32,
}

impl Default for AprilTagConfig {
    fn default() -> Self {
        Self {
            ids: [0, 1, 2, 3],
            max_hamming: 1,
            decimation: 1.0,
            sigma: 0.0,
            refine_edges: true,
            min_margin: 20.0,
        }
    }
}

/// The library's detector handle.
struct Handle(apriltag::Detector);

// SAFETY: `apriltag_detector_t` holds its own worker pool and scratch memory
// and no thread-local state; the handle is owned exclusively by one
// `AprilTagDetector` and only used through `&mut self`, so moving it to
// another thread (the vision thread) is sound. It is not `Sync`.
unsafe impl Send for Handle {}

/// Finds the centres of four tag36h11 tags.
pub struct AprilTagDetector {
    cfg: AprilTagConfig,
    det: Handle,
}

impl std::fmt::Debug for AprilTagDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AprilTagDetector")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

const NAME: &str = "apriltag";

impl AprilTagDetector {
    /// A detector for the configured ids.
    pub fn new(cfg: AprilTagConfig) -> Result<Self, DetectError> {
        let load = |reason: String| DetectError::Load {
            detector: NAME.into(),
            reason,
        };
        if let Some(&id) = cfg.ids.iter().find(|&&id| id >= 587) {
            return Err(load(format!("tag36h11 has ids 0..=586, not {id}")));
        }
        for i in 0..N_CORNERS {
            if cfg.ids[i + 1..].contains(&cfg.ids[i]) {
                return Err(load(format!("id {} given twice", cfg.ids[i])));
            }
        }
        if cfg.max_hamming > 3 {
            return Err(load(format!("max_hamming {} > 3", cfg.max_hamming)));
        }
        if !(cfg.decimation.is_finite() && cfg.decimation >= 1.0) {
            return Err(load(format!("decimation {} must be >= 1", cfg.decimation)));
        }
        if !(cfg.sigma.is_finite() && cfg.sigma >= 0.0 && cfg.min_margin.is_finite()) {
            return Err(load(
                "sigma and min_margin must be finite, sigma >= 0".into(),
            ));
        }
        let mut det = apriltag::Detector::builder()
            .add_family_bits(apriltag::Family::tag_36h11(), cfg.max_hamming as usize)
            .build()
            .map_err(|e| load(e.to_string()))?;
        det.set_thread_number(1);
        det.set_decimation(cfg.decimation);
        det.set_sigma(cfg.sigma);
        det.set_refine_edges(cfg.refine_edges);
        Ok(Self {
            cfg,
            det: Handle(det),
        })
    }

    /// Every tag36h11 detection in the frame: (id, centre, decision margin),
    /// centres in the continuous pixel convention.
    pub fn detect_all(&mut self, frame: &Frame) -> Result<Vec<(u32, Pixel, f32)>, DetectError> {
        let gray = super::quad::to_gray(frame, NAME, Vec::new())?;
        let (w, h) = (gray.width() as usize, gray.height() as usize);
        let mut img =
            apriltag::Image::zeros_with_alignment(w, h, apriltag::image_buf::DEFAULT_ALIGNMENT_U8)
                .map_err(|e| DetectError::Inference {
                    detector: NAME.into(),
                    reason: e.to_string(),
                })?;
        let stride = img.stride();
        let buf = img.as_slice_mut();
        for (y, row) in gray.as_raw().chunks_exact(w).enumerate() {
            buf[y * stride..y * stride + w].copy_from_slice(row);
        }
        Ok(self
            .det
            .0
            .detect(&img)
            .iter()
            .filter(|d| d.hamming() <= self.cfg.max_hamming as usize)
            .map(|d| {
                // AprilTag 3 already reports the continuous convention
                // (measured: a tag drawn centred at (80.3, 50.6) comes back
                // there, not half a pixel off; see tests/it/detect/apriltag.rs).
                (d.id() as u32, d.center(), d.decision_margin())
            })
            .collect())
    }
}

impl KeypointDetector for AprilTagDetector {
    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, DetectError> {
        let all = self.detect_all(frame)?;
        // Best (highest margin) detection per wanted id.
        let mut best: HashMap<u32, (Pixel, f32)> = HashMap::new();
        for (id, c, m) in all {
            if !self.cfg.ids.contains(&id) || m < self.cfg.min_margin {
                continue;
            }
            if best.get(&id).is_none_or(|(_, bm)| m > *bm) {
                best.insert(id, (c, m));
            }
        }
        if best.len() < N_CORNERS {
            return Ok(None);
        }
        let centres: [Pixel; N_CORNERS] = std::array::from_fn(|i| best[&self.cfg.ids[i]].0);
        Ok(Some(Detection {
            corners: order_corners(centres),
            scores: [1.0; N_CORNERS],
        }))
    }

    fn name(&self) -> &str {
        NAME
    }
}
