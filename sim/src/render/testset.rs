//! Frozen, seeded test sets: the images are defined by seeds, camera poses
//! and the renderer version (kept under version control as JSON), never
//! stored as PNGs. `sim/testsets/v1.json` is the first one; it is written by
//! [`generate_v1`] (run the ignored test `write_testset_v1`) and then frozen.
//! `sim/testsets/v2.json` ([`generate_v2`], renderer v4) draws every image
//! from held-out appearance families ([`super::look::Split`]) and adds
//! frames with no tea bag in view (subset `empty`).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{
    Distortion, FrameOptions, GroundTruth, Intrinsics, LookRanges, Motion, RENDERER_VERSION,
    Ranges, RenderError, Renderer, Scene, SceneParams, Shadow, Split, look_at_pose,
};

/// The named subsets, in file order.
pub const SUBSETS: [&str; 6] = [
    "clean",
    "low_light",
    "shadow_corner",
    "distractors",
    "motion_blur",
    "steep_view",
];

/// The subsets of v2, in file order: one held-out family each, all of them
/// at once, and frames with no tea bag in view.
pub const V2_SUBSETS: [&str; 5] = [
    "kraft_paper",
    "check_table",
    "serif_font",
    "all_held_out",
    "empty",
];

/// The subset of frames without a tea bag in view.
pub const EMPTY_SUBSET: &str = "empty";

/// Renderer version v1 was frozen with.
pub const V1_RENDERER_VERSION: u32 = 3;

/// Camera pose as stored in a spec: translation (m) and unit quaternion
/// (x, y, z, w) of the camera frame in the world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseSpec {
    /// Camera position in the world (m).
    pub translation: [f64; 3],
    /// Camera orientation, quaternion x, y, z, w.
    pub rotation_xyzw: [f64; 4],
}

impl PoseSpec {
    /// From an isometry.
    pub fn from_isometry(p: &Isometry3<f64>) -> Self {
        let q = p.rotation.coords;
        Self {
            translation: p.translation.vector.into(),
            rotation_xyzw: [q.x, q.y, q.z, q.w],
        }
    }

    /// To an isometry (the quaternion is renormalised).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.rotation_xyzw;
        Isometry3::from_parts(
            Translation3::from(self.translation),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }
}

/// Camera motion during the exposure (motion-blur subset).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionSpec {
    /// Camera-frame twist (vx, vy, vz, ωx, ωy, ωz), m/s and rad/s.
    pub twist: [f64; 6],
    /// Exposure (s).
    pub exposure_s: f64,
}

impl From<Motion> for MotionSpec {
    fn from(m: Motion) -> Self {
        Self {
            twist: m.twist,
            exposure_s: m.exposure_s,
        }
    }
}

/// One image of a test set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestImage {
    /// Unique id, e.g. `clean-007`.
    pub id: String,
    /// Subset name (one of [`SUBSETS`]).
    pub subset: String,
    /// Scene seed for [`SceneParams::random`].
    pub seed: u64,
    /// Camera pose.
    pub pose: PoseSpec,
    /// Motion blur, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionSpec>,
    /// Renderer-v4 look drawn from the seed with these families, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub look: Option<Split>,
    /// Intrinsics (from the spec header).
    #[serde(skip)]
    pub intrinsics: Option<Intrinsics>,
    /// Renderer version the spec was frozen with (from the header).
    #[serde(skip)]
    pub renderer_version: u32,
}

/// A test-set file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestSetSpec {
    /// Name, e.g. `v1`.
    pub name: String,
    /// Renderer version the images were defined (and looked at) with.
    pub renderer_version: u32,
    /// Camera intrinsics for every image.
    pub intrinsics: Intrinsics,
    /// Subset names.
    pub subsets: Vec<String>,
    /// The images.
    pub images: Vec<TestImage>,
}

/// Why a test set could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum TestSetError {
    /// The file could not be read.
    #[error("test set {path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The file is not a valid spec.
    #[error("test set {path}: {reason}")]
    Parse {
        /// File.
        path: PathBuf,
        /// What was wrong (with the JSON position).
        reason: String,
    },
    /// An image names a subset the renderer does not know.
    #[error("test set {path}: image {id} has unknown subset {subset:?}")]
    UnknownSubset {
        /// File.
        path: PathBuf,
        /// Image id.
        id: String,
        /// The subset.
        subset: String,
    },
}

/// Load a spec and return its images (header values copied into each).
pub fn load(path: &Path) -> Result<Vec<TestImage>, TestSetError> {
    let text = std::fs::read_to_string(path).map_err(|source| TestSetError::Io {
        path: path.to_owned(),
        source,
    })?;
    let spec: TestSetSpec = serde_json::from_str(&text).map_err(|e| TestSetError::Parse {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    if !spec.intrinsics.is_valid() {
        return Err(TestSetError::Parse {
            path: path.to_owned(),
            reason: format!("invalid intrinsics {:?}", spec.intrinsics),
        });
    }
    let mut out = spec.images;
    for t in &mut out {
        if !SUBSETS.contains(&t.subset.as_str()) && !V2_SUBSETS.contains(&t.subset.as_str()) {
            return Err(TestSetError::UnknownSubset {
                path: path.to_owned(),
                id: t.id.clone(),
                subset: t.subset.clone(),
            });
        }
        t.intrinsics = Some(spec.intrinsics);
        t.renderer_version = spec.renderer_version;
    }
    Ok(out)
}

/// The scene ranges behind each subset.
pub fn subset_ranges(subset: &str) -> Ranges {
    match subset {
        "clean" => Ranges::clean(),
        "low_light" => Ranges::low_light(),
        "shadow_corner" => Ranges {
            shadow_probability: 0.0,
            ..Ranges::clean()
        },
        "distractors" => Ranges::cluttered(),
        _ => Ranges::default(),
    }
}

impl TestImage {
    /// The camera pose.
    pub fn pose(&self) -> Isometry3<f64> {
        self.pose.to_isometry()
    }

    /// The scene: drawn from the seed with the subset's ranges; for
    /// `shadow_corner` a shadow is laid over the corner that appears
    /// bottom-right (corner 3) from this pose.
    pub fn scene_params(&self) -> SceneParams {
        let mut p = SceneParams::random(self.seed, &subset_ranges(&self.subset));
        if let Some(split) = self.look {
            p.apply_look(self.seed, split, &LookRanges::default());
        }
        if self.subset == "shadow_corner" {
            let k = self.intrinsics.unwrap_or_else(Intrinsics::zed_mini_320x180);
            let gt = super::truth::compute(
                &super::CameraModel::pinhole(k),
                &self.pose(),
                p.bag().map(|b| b.corners_world()).unwrap_or_default(),
                None,
                |_| false,
            );
            let c = gt.corners_world[2];
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0x5AD0);
            let s = Shadow::random_over_point([c[0], c[1]], &mut rng);
            p.shadow = Some(s);
        }
        p
    }

    /// Whether the frame has no tea bag in view (the detector must say so).
    pub fn is_empty(&self) -> bool {
        self.subset == EMPTY_SUBSET
    }

    /// Frame options (motion blur).
    pub fn frame_options(&self) -> FrameOptions {
        FrameOptions {
            frame_index: self.seed,
            motion: self.motion.map(|m| Motion {
                twist: m.twist,
                exposure_s: m.exposure_s,
            }),
        }
    }
}

/// Render one test image into `buf` (W × H × 3) and return its ground truth.
pub fn render_test_image(t: &TestImage, buf: &mut [u8]) -> Result<GroundTruth, RenderError> {
    render_test_scene(t, &Scene::new(&t.scene_params())?, buf)
}

/// Render test image `t`'s camera, pose and frame options with `scene`
/// instead of the one its seed gives (e.g. those parameters with photos
/// added, compiled by `Scene::with_photos`).
pub fn render_test_scene(
    t: &TestImage,
    scene: &Scene,
    buf: &mut [u8],
) -> Result<GroundTruth, RenderError> {
    let k = t.intrinsics.unwrap_or_else(Intrinsics::zed_mini_320x180);
    let mut r = Renderer::new(k, Distortion::default())?;
    r.render(scene, &t.pose(), &t.frame_options(), buf)
}

/// Ground truth of a test image without rendering (visibility ignores
/// occlusion by distractors: use [`render_test_image`] for that).
pub fn ground_truth(t: &TestImage) -> GroundTruth {
    let k = t.intrinsics.unwrap_or_else(Intrinsics::zed_mini_320x180);
    let p = match t.look {
        // Without a look the corners do not depend on the subset's shadow.
        None => SceneParams::random(t.seed, &subset_ranges(&t.subset)),
        Some(_) => t.scene_params(),
    };
    super::truth::compute(
        &super::CameraModel::pinhole(k),
        &t.pose(),
        p.truth_points(),
        None,
        |_| false,
    )
}

/// Build the v1 spec: 70 images per subset at 320 × 180, camera 0.12–0.35 m
/// from the bag, tilts up to 25° (35–55° for `steep_view`), facing away
/// from the robot base like the OMX wrist, every corner ≥ 4 px inside.
pub fn generate_v1() -> TestSetSpec {
    let k = Intrinsics::zed_mini_320x180();
    let mut rng = ChaCha8Rng::seed_from_u64(0x1B5D_7E57_0001);
    let mut images = Vec::new();
    for subset in SUBSETS {
        let mut n = 0;
        while n < 70 {
            let seed: u64 = rng.random();
            let scene = SceneParams::random(seed, &subset_ranges(subset));
            let bag = scene.bag().expect("tea bag scene").clone();
            let renderer = Renderer::new(k, Distortion::default()).expect("valid intrinsics");
            let tilt_range = if subset == "steep_view" {
                0.61..0.96
            } else {
                0.0..0.44
            };
            let mut found = None;
            for _ in 0..200 {
                let d = rng.random_range(0.12..0.35);
                let tilt = rng.random_range(tilt_range.clone());
                let az = std::f64::consts::PI + rng.random_range(-1.2..1.2);
                let roll = rng.random_range(-0.4..0.4);
                let aim = [
                    bag.center[0] + rng.random_range(-0.01..0.01),
                    bag.center[1] + rng.random_range(-0.01..0.01),
                    0.0,
                ];
                let pose = look_at_pose(aim, d, tilt, az, roll);
                let gt = super::truth::compute(
                    renderer.model(),
                    &pose,
                    bag.corners_world(),
                    None,
                    |_| false,
                );
                if all_inside(&gt.corners, &k) {
                    found = Some(pose);
                    break;
                }
            }
            let Some(pose) = found else {
                continue;
            };
            let motion =
                (subset == "motion_blur").then(|| MotionSpec::from(Motion::random(&mut rng)));
            images.push(TestImage {
                id: format!("{subset}-{n:03}"),
                subset: subset.to_owned(),
                seed,
                pose: PoseSpec::from_isometry(&pose),
                motion,
                look: None,
                intrinsics: None,
                renderer_version: V1_RENDERER_VERSION,
            });
            n += 1;
        }
    }
    spec("v1", V1_RENDERER_VERSION, k, &SUBSETS, images)
}

/// A spec's header around its images.
fn spec(
    name: &str,
    renderer_version: u32,
    intrinsics: Intrinsics,
    subsets: &[&str],
    images: Vec<TestImage>,
) -> TestSetSpec {
    TestSetSpec {
        name: name.into(),
        renderer_version,
        intrinsics,
        subsets: subsets.iter().map(|s| s.to_string()).collect(),
        images,
    }
}

/// How many images each v2 subset has.
fn v2_count(subset: &str) -> usize {
    if subset == EMPTY_SUBSET { 200 } else { 150 }
}

/// The held-out families of a v2 image: its subset's, or for an empty
/// frame each held-out split in turn.
fn v2_split(subset: &str, n: usize) -> Split {
    match subset {
        "kraft_paper" => Split::HeldOutPaper,
        "check_table" => Split::HeldOutTable,
        "serif_font" => Split::HeldOutFont,
        "all_held_out" => Split::HeldOutAll,
        _ => Split::ALL[1 + n % 4],
    }
}

/// Build the v2 spec (renderer v4): 150 images in each of four held-out
/// subsets — kraft paper, check cloth, the serif font, all three — with the
/// bag 20–150 px long at 320 × 180 (camera 0.07–0.6 m away), tilts up to
/// 35°, rolls up to ±35°, every corner ≥ 4 px inside and a tenth with
/// motion blur; and 200 frames of the same scenes with the bag wholly out
/// of view (every corner beyond one image side by 8 px or more).
pub fn generate_v2() -> TestSetSpec {
    let k = Intrinsics::zed_mini_320x180();
    let renderer = Renderer::new(k, Distortion::default()).expect("valid intrinsics");
    let mut rng = ChaCha8Rng::seed_from_u64(0x1B5D_7E57_0002);
    let mut images = Vec::new();
    for subset in V2_SUBSETS {
        let mut n = 0;
        while n < v2_count(subset) {
            let mut t = TestImage {
                id: format!("{subset}-{n:03}"),
                subset: subset.to_owned(),
                seed: rng.random(),
                pose: PoseSpec::from_isometry(&Isometry3::identity()),
                motion: None,
                look: Some(v2_split(subset, n)),
                intrinsics: Some(k),
                renderer_version: RENDERER_VERSION,
            };
            let p = t.scene_params();
            let Some(bag) = p.bag() else { continue };
            let view = if subset == EMPTY_SUBSET {
                empty_view(&mut rng, &renderer, &p, bag.center)
            } else {
                bag_view(&mut rng, &renderer, &p, bag.center, bag.length)
            };
            let Some(pose) = view else { continue };
            t.pose = PoseSpec::from_isometry(&pose);
            t.motion = rng
                .random_bool(0.1)
                .then(|| MotionSpec::from(Motion::random(&mut rng)));
            t.intrinsics = None;
            images.push(t);
            n += 1;
        }
    }
    spec("v2", RENDERER_VERSION, k, &V2_SUBSETS, images)
}

/// A camera pose that sees the bag of `p` whole, its long side drawn to be
/// 20–150 px long; `None` after 200 tries.
pub fn bag_view(
    rng: &mut ChaCha8Rng,
    renderer: &Renderer,
    p: &SceneParams,
    center: [f64; 2],
    length: f64,
) -> Option<Isometry3<f64>> {
    let k = renderer.intrinsics();
    for _ in 0..200 {
        let px = rng.random_range(20.0..150.0);
        let d = (k.fx * length / px).clamp(0.07, 0.6);
        let tilt = rng.random_range(0.0..0.6);
        let az = std::f64::consts::PI + rng.random_range(-1.2..1.2);
        let roll = rng.random_range(-0.6..0.6);
        let aim = [
            center[0] + rng.random_range(-0.01..0.01),
            center[1] + rng.random_range(-0.01..0.01),
            0.0,
        ];
        let pose = look_at_pose(aim, d, tilt, az, roll);
        let gt = super::truth::compute(renderer.model(), &pose, p.truth_points(), None, |_| false);
        if all_inside(&gt.corners, k) {
            return Some(pose);
        }
    }
    None
}

/// A camera pose over the table of `p` that sees none of its tea bag:
/// every corner beyond the same image side by 8 px or more (so no edge
/// crosses the image either); `None` after 200 tries.
pub fn empty_view(
    rng: &mut ChaCha8Rng,
    renderer: &Renderer,
    p: &SceneParams,
    center: [f64; 2],
) -> Option<Isometry3<f64>> {
    let k = renderer.intrinsics();
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    for _ in 0..200 {
        let r = rng.random_range(0.08..0.3);
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let aim = [center[0] + r * a.cos(), center[1] + r * a.sin(), 0.0];
        let d = rng.random_range(0.1..0.45);
        let tilt = rng.random_range(0.0..0.6);
        let az = std::f64::consts::PI + rng.random_range(-1.2..1.2);
        let roll = rng.random_range(-0.6..0.6);
        let pose = look_at_pose(aim, d, tilt, az, roll);
        let gt = super::truth::compute(renderer.model(), &pose, p.truth_points(), None, |_| false);
        let c = &gt.corners;
        if gt.depth.iter().any(|z| *z <= 0.0) || c.iter().any(|q| !q[0].is_finite()) {
            continue;
        }
        let beyond = |f: &dyn Fn(&[f64; 2]) -> bool| c.iter().all(f);
        if beyond(&|q| q[0] < -8.0)
            || beyond(&|q| q[0] > w + 8.0)
            || beyond(&|q| q[1] < -8.0)
            || beyond(&|q| q[1] > h + 8.0)
        {
            return Some(pose);
        }
    }
    None
}

/// Whether every corner lies at least 4 px inside the image: a test
/// image's pose is kept only when the whole bag is in view.
fn all_inside(corners: &[[f64; 2]; 4], k: &Intrinsics) -> bool {
    corners.iter().all(|c| {
        c[0] >= 4.0
            && c[0] <= f64::from(k.width) - 4.0
            && c[1] >= 4.0
            && c[1] <= f64::from(k.height) - 4.0
    })
}
