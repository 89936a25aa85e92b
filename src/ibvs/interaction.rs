//! Point-feature interaction matrices (image Jacobians).
//!
//! For a point at normalized `(x, y)` and depth `Z`, `ẋ = Lx · V` with
//! `V = (v; ω)` the camera twist in camera axes:
//!
//! ```text
//! Lx = [ −1/Z   0    x/Z   x·y     −(1+x²)   y ]
//!      [  0   −1/Z   y/Z   1+y²     −x·y    −x ]
//! ```
//!
//! In pixels, `u̇ = fx·ẋ`, `v̇ = fy·ẏ`, so the pixel matrix is the
//! normalized one with its rows scaled by `fx` and `fy`.

use nalgebra::{DMatrix, SMatrix};

use super::{IbvsError, Intrinsics};
use crate::keypoints::Pixel;

/// 2×6 interaction matrix of one point in normalized coordinates.
#[inline]
pub fn point_interaction_normalized(x: f64, y: f64, z: f64) -> SMatrix<f64, 2, 6> {
    let iz = 1.0 / z;
    SMatrix::<f64, 2, 6>::new(
        -iz,
        0.0,
        x * iz,
        x * y,
        -(1.0 + x * x),
        y,
        0.0,
        -iz,
        y * iz,
        1.0 + y * y,
        -x * y,
        -x,
    )
}

/// 2×6 interaction matrix of one point in pixel units.
#[inline]
pub fn point_interaction_px(k: &Intrinsics, p: Pixel, z: f64) -> SMatrix<f64, 2, 6> {
    let [x, y] = k.pixel_to_normalized(p);
    let mut l = point_interaction_normalized(x, y, z);
    for c in 0..6 {
        l[(0, c)] *= k.fx;
        l[(1, c)] *= k.fy;
    }
    l
}

/// 8×6 pixel interaction matrix of four interleaved points `(u1, v1, …)`.
/// Allocation-free (the control hot path).
pub fn interaction_px4(k: &Intrinsics, s: &[f64; 8], z: &[f64; 4]) -> SMatrix<f64, 8, 6> {
    let mut l = SMatrix::<f64, 8, 6>::zeros();
    for i in 0..4 {
        let li = point_interaction_px(k, [s[2 * i], s[2 * i + 1]], z[i]);
        l.fixed_view_mut::<2, 6>(2 * i, 0).copy_from(&li);
    }
    l
}

/// 8×6 normalized interaction matrix of four interleaved normalized points.
pub fn interaction_normalized4(x: &[f64; 8], z: &[f64; 4]) -> SMatrix<f64, 8, 6> {
    let mut l = SMatrix::<f64, 8, 6>::zeros();
    for i in 0..4 {
        let li = point_interaction_normalized(x[2 * i], x[2 * i + 1], z[i]);
        l.fixed_view_mut::<2, 6>(2 * i, 0).copy_from(&li);
    }
    l
}

/// (2N)×6 pixel interaction matrix of N points (allocates; for any N).
pub fn interaction_px(
    k: &Intrinsics,
    points: &[Pixel],
    depths: &[f64],
) -> Result<DMatrix<f64>, IbvsError> {
    if points.len() != depths.len() || points.is_empty() {
        return Err(IbvsError::Length {
            what: "points vs depths",
            expected: points.len(),
            got: depths.len(),
        });
    }
    let mut l = DMatrix::<f64>::zeros(2 * points.len(), 6);
    for (i, (&p, &z)) in points.iter().zip(depths).enumerate() {
        super::check_depth(i, z)?;
        l.fixed_view_mut::<2, 6>(2 * i, 0)
            .copy_from(&point_interaction_px(k, p, z));
    }
    Ok(l)
}
