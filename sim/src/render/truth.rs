//! Ground truth: where the target's corners land in the image.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use super::camera_model::CameraModel;

/// Ground truth of one rendered frame, corners in the contract order
/// (TL, TR, BR, BL by image position: corner 1 has the smallest u + v, ties
/// to the smaller v, then clockwise in the image), continuous pixel
/// coordinates (pixel (i, j) covers [i, i+1) × [j, j+1)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// Image positions (u, v) in pixels; NaN where the point is behind the
    /// camera.
    pub corners: [[f64; 2]; 4],
    /// The same points in the world frame (m).
    pub corners_world: [[f64; 3]; 4],
    /// Depth along the optical axis (camera z, m).
    pub depth: [f64; 4],
    /// Inside the image rectangle [0, W) × [0, H).
    pub in_image: [bool; 4],
    /// In the image and not covered by a distractor lying on top.
    pub visible: [bool; 4],
    /// For the AprilTag variant: the tag id at each ordered position (the
    /// points are then the tag centres).
    pub tag_ids: Option<[u32; 4]>,
}

impl GroundTruth {
    /// True when all four points are inside the image.
    pub fn all_in_image(&self) -> bool {
        self.in_image.iter().all(|&b| b)
    }

    /// The corners as relative coordinates (u / W, v / H), the dataset and
    /// network convention.
    pub fn relative(&self, width: u32, height: u32) -> [[f64; 2]; 4] {
        self.corners
            .map(|[u, v]| [u / f64::from(width), v / f64::from(height)])
    }
}

pub use ibvs_core::corners::corner_order;

/// Project four world points and order them. `occluded(i)` says whether
/// point i (input order) is covered by something on top of it.
pub(crate) fn compute(
    model: &CameraModel,
    pose: &Isometry3<f64>,
    world: [[f64; 3]; 4],
    ids: Option<[u32; 4]>,
    occluded: impl Fn(usize) -> bool,
) -> GroundTruth {
    let inv = pose.inverse();
    let (w, h) = (
        f64::from(model.intrinsics.width),
        f64::from(model.intrinsics.height),
    );
    let mut px = [[f64::NAN; 2]; 4];
    let mut depth = [0.0; 4];
    for i in 0..4 {
        let pc = inv * Point3::from(world[i]);
        depth[i] = pc.z;
        if let Some(p) = model.project(&pc.coords) {
            px[i] = p;
        }
    }
    let order = if px.iter().all(|p| p[0].is_finite()) {
        corner_order(&px)
    } else {
        [0, 1, 2, 3]
    };
    let in_img = |p: [f64; 2]| p[0] >= 0.0 && p[0] < w && p[1] >= 0.0 && p[1] < h;
    GroundTruth {
        corners: order.map(|i| px[i]),
        corners_world: order.map(|i| world[i]),
        depth: order.map(|i| depth[i]),
        in_image: order.map(|i| in_img(px[i])),
        visible: order.map(|i| in_img(px[i]) && !occluded(i)),
        tag_ids: ids.map(|ids| order.map(|i| ids[i])),
    }
}
