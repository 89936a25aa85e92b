//! Keeping corner identities across frames.
//!
//! Detectors order corners by image position (TL, TR, BR, BL), so when the
//! target rotates past the image diagonal the labels jump by one. The
//! controller instead keeps *physical* correspondence: it relabels each new
//! detection by the cyclic shift that moves it least from the previous
//! estimate (DESIGN.md, Corners).

use crate::keypoints::{N_CORNERS, Pixel};

/// `detected` cyclically shifted to best match `previous`: returns the
/// relabelled corners (`out[i] = detected[(i + shift) % 4]`) and the shift,
/// chosen to minimise the total Euclidean distance to `previous`
/// (ties: the smallest shift, so no change wins).
pub fn match_cyclic(
    previous: &[Pixel; N_CORNERS],
    detected: &[Pixel; N_CORNERS],
) -> ([Pixel; N_CORNERS], usize) {
    let mut best = (f64::INFINITY, 0usize);
    for shift in 0..N_CORNERS {
        let cost: f64 = (0..N_CORNERS)
            .map(|i| {
                let d = detected[(i + shift) % N_CORNERS];
                let p = previous[i];
                (d[0] - p[0]).hypot(d[1] - p[1])
            })
            .sum();
        if cost < best.0 {
            best = (cost, shift);
        }
    }
    let shift = best.1;
    (
        std::array::from_fn(|i| detected[(i + shift) % N_CORNERS]),
        shift,
    )
}
