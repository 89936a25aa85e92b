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

/// Why `c` (pixels of a `width` × `height` image) is not a usable goal
/// quadrilateral, or `None`: it must be convex and clockwise in y-down
/// image coordinates (TL, TR, BR, BL), in the contract's order, and every
/// side at least [`MIN_GOAL_SIDE`] of the image width long. Why the side
/// floor: a goal crammed into a few pixels asks the arm to back away until
/// the bag is tiny (an operator goal of that kind drove q2 to −1.44 rad and
/// lost the bag), and the detector's sub-pixel noise becomes a large part
/// of each side.
pub fn goal_quad_problem(c: &[Pixel; N_CORNERS], width: u32) -> Option<String> {
    let cross = |i: usize| {
        let (a, b, d) = (c[i], c[(i + 1) % N_CORNERS], c[(i + 2) % N_CORNERS]);
        (b[0] - a[0]) * (d[1] - b[1]) - (b[1] - a[1]) * (d[0] - b[0])
    };
    if !(0..N_CORNERS).all(|i| cross(i) > 0.0) {
        return Some(
            "is not a convex clockwise quadrilateral (TL, TR, BR, BL in image coordinates)".into(),
        );
    }
    let min_side = MIN_GOAL_SIDE * f64::from(width);
    for i in 0..N_CORNERS {
        let (a, b) = (c[i], c[(i + 1) % N_CORNERS]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len < min_side {
            return Some(format!(
                "side {}-{} is {len:.1} px, shorter than {min_side:.1} px ({} of the image width)",
                i + 1,
                (i + 1) % N_CORNERS + 1,
                MIN_GOAL_SIDE
            ));
        }
    }
    let ordered = order_corners(*c);
    if ordered != *c {
        return Some(format!(
            "is not in the order TL, TR, BR, BL (corner 1 has the smallest u + v, then \
             clockwise); reordered it would be {ordered:?}"
        ));
    }
    None
}

/// The shortest side of a goal quadrilateral, as a fraction of the image
/// width: 10 px at 320 × 180, 40 px at 1280 × 720.
pub const MIN_GOAL_SIDE: f64 = 1.0 / 32.0;

#[cfg(test)]
mod tests {
    #[test]
    fn goal_quads_must_be_usable() {
        use super::goal_quad_problem as p;
        let good = [
            [100.0, 100.0],
            [300.0, 100.0],
            [300.0, 250.0],
            [100.0, 250.0],
        ];
        assert_eq!(p(&good, 1280), None);
        // All on one pixel, flipped vertically, crammed into a corner.
        assert!(p(&[[1.0, 1.0]; 4], 1280).unwrap().contains("convex"));
        let flipped = [good[3], good[2], good[1], good[0]];
        assert!(p(&flipped, 1280).unwrap().contains("convex"));
        let tiny = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]];
        assert!(p(&tiny, 1280).unwrap().contains("shorter than 40.0 px"));
        // A bow tie (not convex) and a quad numbered from another corner.
        let bow = [good[0], good[2], good[1], good[3]];
        assert!(p(&bow, 1280).unwrap().contains("convex"));
        let rotated = [good[1], good[2], good[3], good[0]];
        assert!(p(&rotated, 1280).unwrap().contains("order"));
    }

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
