//! Timestamped keypoints: what the vision thread hands the control thread.
//! [`Pixel`] and the corner-order rule come from the bottom crate
//! ([`ibvs_core::corners`]), shared with the renderer.
//!
//! Corners are in the paper's order (TL, TR, BR, BL by image position, see
//! DESIGN.md) and in *pixel* coordinates of the image the detector saw, in
//! the continuous convention (pixel (i, j) covers [i, i+1) × [j, j+1)). The
//! image size travels with them so the controller can scale to the
//! intrinsics' resolution.

use std::time::Duration;

pub use ibvs_core::corners::{N_CORNERS, Pixel, first_corner, order_corners};

/// The four ordered corners from one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoints {
    /// Sequence number of the camera frame these came from.
    pub frame_seq: u64,
    /// Capture (exposure) time on the shared clock: feature age is
    /// `now - stamp`, not the time the detector finished.
    pub stamp: Duration,
    /// Width and height of the image the corners are measured in.
    pub image_size: [u32; 2],
    /// TL, TR, BR, BL in pixels.
    pub corners: [Pixel; N_CORNERS],
    /// Per-corner confidence in [0, 1] (1 when the detector gives none).
    pub scores: [f32; N_CORNERS],
    /// Wall time the detector took, for telemetry.
    pub inference: Duration,
}

impl Keypoints {
    /// The corners as the interleaved feature vector (u1, v1, …, u4, v4).
    pub fn feature_vector(&self) -> [f64; 2 * N_CORNERS] {
        let mut s = [0.0; 2 * N_CORNERS];
        for (i, c) in self.corners.iter().enumerate() {
            s[2 * i] = c[0];
            s[2 * i + 1] = c[1];
        }
        s
    }

    /// True when every coordinate is finite and inside the image.
    pub fn is_plausible(&self) -> bool {
        let [w, h] = self.image_size;
        self.corners.iter().all(|c| {
            c[0].is_finite()
                && c[1].is_finite()
                && (0.0..=f64::from(w)).contains(&c[0])
                && (0.0..=f64::from(h)).contains(&c[1])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feature_vector_interleaves() {
        let k = Keypoints {
            frame_seq: 0,
            stamp: Duration::ZERO,
            image_size: [320, 180],
            corners: [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]],
            scores: [1.0; 4],
            inference: Duration::ZERO,
        };
        assert_eq!(k.feature_vector(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        assert!(k.is_plausible());
        let mut bad = k;
        bad.corners[2][0] = f64::NAN;
        assert!(!bad.is_plausible());
        bad.corners[2][0] = 400.0;
        assert!(!bad.is_plausible());
    }
}
