//! Corners and their order (DESIGN.md, Corners): four corners ordered by
//! image position, 1 top-left, 2 top-right, 3 bottom-right, 4 bottom-left.
//! Corner 1 is the one with the smallest u + v (ties: smaller v); the
//! others follow clockwise as seen in the image (y down).
//!
//! One rule for everyone who orders corners: the renderer's ground truth,
//! the detectors, the dataset tools. (The training code in train/data.py
//! applies the same rule in Python; its tests pin it to this one's
//! examples.)

/// Number of corners of the target (a planar quadrilateral).
pub const N_CORNERS: usize = 4;

/// One pixel position (u right, v down), continuous convention.
pub type Pixel = [f64; 2];

/// Index of the corner that DESIGN.md calls corner 1: smallest u + v, ties
/// broken by smaller v (an exact tie on both keeps the earlier index).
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

/// The permutation that puts four corners of a convex quadrilateral into
/// the contract order: sort by angle about the centroid (increasing
/// atan2(v, u) is clockwise with y down), then rotate so that
/// [`first_corner`] comes first. `order[k]` is the input index of corner
/// k + 1.
pub fn corner_order(p: &[Pixel; N_CORNERS]) -> [usize; N_CORNERS] {
    let cx = p.iter().map(|c| c[0]).sum::<f64>() / N_CORNERS as f64;
    let cy = p.iter().map(|c| c[1]).sum::<f64>() / N_CORNERS as f64;
    let mut idx: [usize; N_CORNERS] = std::array::from_fn(|i| i);
    idx.sort_by(|&a, &b| {
        let ta = (p[a][1] - cy).atan2(p[a][0] - cx);
        let tb = (p[b][1] - cy).atan2(p[b][0] - cx);
        ta.total_cmp(&tb)
    });
    let start = first_corner(&idx.map(|i| p[i]));
    std::array::from_fn(|k| idx[(start + k) % N_CORNERS])
}

/// The four corners in the contract order ([`corner_order`]).
pub fn order_corners(corners: [Pixel; N_CORNERS]) -> [Pixel; N_CORNERS] {
    corner_order(&corners).map(|i| corners[i])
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
        let p = [br, tl, bl, tr];
        assert_eq!(corner_order(&p), [1, 3, 0, 2]);
    }

    #[test]
    fn diamond_tie_breaks_on_smaller_v() {
        // A square rotated 45°: the top and left corners tie on u + v.
        let top = [50.0, 0.0];
        let left = [0.0, 50.0];
        let bottom = [50.0, 100.0];
        let right = [100.0, 50.0];
        let o = order_corners([bottom, right, left, top]);
        assert_eq!(o[0], top, "tie on u+v goes to the smaller v");
        assert_eq!(o, [top, right, bottom, left]);
    }
}
