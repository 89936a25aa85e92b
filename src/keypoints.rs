//! Timestamped keypoints: what the vision thread hands the control thread.
//!
//! Corners are in the paper's order (TL, TR, BR, BL by image position, see
//! DESIGN.md) and in *pixel* coordinates of the image the detector saw, in
//! the continuous convention (pixel (i, j) covers [i, i+1) × [j, j+1)). The
//! image size travels with them so the controller can scale to the
//! intrinsics' resolution.

use std::time::Duration;

/// Number of tracked corners (a planar quadrilateral target).
pub const N_CORNERS: usize = 4;

/// One pixel position (u right, v down).
pub type Pixel = [f64; 2];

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

/// Index of the corner that DESIGN.md calls corner 1: smallest u + v, ties
/// broken by smaller v.
pub fn first_corner(corners: &[Pixel; N_CORNERS]) -> usize {
    let mut best = 0;
    for i in 1..N_CORNERS {
        let (a, b) = (corners[i], corners[best]);
        let (sa, sb) = (a[0] + a[1], b[0] + b[1]);
        if sa < sb || (sa == sb && a[1] < b[1]) {
            best = i;
        }
    }
    best
}

/// Put four corners of a convex quadrilateral into the contract order:
/// corner 1 as in [`first_corner`], then clockwise as seen in the image
/// (y down).
pub fn order_corners(corners: [Pixel; N_CORNERS]) -> [Pixel; N_CORNERS] {
    let cx = corners.iter().map(|c| c[0]).sum::<f64>() / N_CORNERS as f64;
    let cy = corners.iter().map(|c| c[1]).sum::<f64>() / N_CORNERS as f64;
    // Clockwise in an image with y down is increasing atan2(v, u).
    let mut sorted = corners;
    sorted.sort_by(|a, b| {
        let ta = (a[1] - cy).atan2(a[0] - cx);
        let tb = (b[1] - cy).atan2(b[0] - cx);
        ta.total_cmp(&tb)
    });
    let start = first_corner(&sorted);
    std::array::from_fn(|i| sorted[(start + i) % N_CORNERS])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_a_shuffled_rectangle() {
        let tl = [10.0, 20.0];
        let tr = [100.0, 22.0];
        let br = [98.0, 80.0];
        let bl = [12.0, 78.0];
        for perm in [[br, tl, bl, tr], [bl, br, tr, tl], [tl, tr, br, bl]] {
            assert_eq!(order_corners(perm), [tl, tr, br, bl]);
        }
    }

    #[test]
    fn diamond_tie_breaks_on_smaller_v() {
        // A square rotated 45°: top and left corners tie on u + v? Pick a
        // configuration where two corners have equal u + v.
        let top = [50.0, 0.0];
        let left = [0.0, 50.0];
        let bottom = [50.0, 100.0];
        let right = [100.0, 50.0];
        let o = order_corners([bottom, right, left, top]);
        assert_eq!(o[0], top, "tie on u+v goes to the smaller v");
        assert_eq!(o, [top, right, bottom, left]);
    }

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
