//! Frozen, seeded test sets: the images are defined by seeds, camera poses
//! and the renderer version (kept under version control as JSON), never
//! stored as PNGs. `sim/testsets/v1.json` is the first one; it is written by
//! [`generate_v1`] (run the ignored test `write_testset_v1`) and then frozen.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{
    Distortion, FrameOptions, GroundTruth, Intrinsics, Motion, RENDERER_VERSION, Ranges,
    RenderError, Renderer, Scene, SceneParams, Shadow, look_at_pose,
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
        if !SUBSETS.contains(&t.subset.as_str()) {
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
            let mut s = Shadow::over_point(
                [c[0], c[1]],
                rng.random_range(0.0..std::f64::consts::TAU),
                rng.random_range(0.012..0.03),
                rng.random_range(0.0015..0.008),
            );
            s.strength = rng.random_range(0.75..1.0);
            p.shadow = Some(s);
        }
        p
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
    let p = SceneParams::random(t.seed, &subset_ranges(&t.subset));
    super::truth::compute(
        &super::CameraModel::pinhole(k),
        &t.pose(),
        p.bag().map(|b| b.corners_world()).unwrap_or_default(),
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
                let inside = gt.corners.iter().all(|c| {
                    c[0] >= 4.0
                        && c[0] <= f64::from(k.width) - 4.0
                        && c[1] >= 4.0
                        && c[1] <= f64::from(k.height) - 4.0
                });
                if inside {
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
                intrinsics: None,
                renderer_version: RENDERER_VERSION,
            });
            n += 1;
        }
    }
    TestSetSpec {
        name: "v1".into(),
        renderer_version: RENDERER_VERSION,
        intrinsics: k,
        subsets: SUBSETS.iter().map(|s| s.to_string()).collect(),
        images,
    }
}
