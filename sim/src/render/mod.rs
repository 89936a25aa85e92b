//! Scene renderer: the table and the tea bag seen from the wrist camera.
//!
//! Every pixel's ray is intersected with the table plane z = 0 (world =
//! robot base frame) and the scene is evaluated at the hit point: table
//! texture, tea bag (paper, seal, tea, label, string and tag), distractor
//! objects, lighting with a cast shadow, then vignetting, sensor noise, an
//! sRGB response and optionally JPEG-like blocks. Images and ground truth
//! are reproducible from [`SceneParams`] (drawn from a seed) and the pose.
//!
//! Conventions:
//! - camera pose: `Isometry3<f64>` of the camera frame in the world; camera
//!   z forward, x right, y down;
//! - pixels: continuous, pixel (i, j) covers [i, i+1) × [j, j+1), centre at
//!   (i + 0.5, j + 0.5); a camera point projects to u = fx·X/Z + u0 (plus
//!   distortion) — see [`CameraModel`];
//! - ground-truth corners: the unrounded rectangle's corners, ordered TL,
//!   TR, BR, BL by image position ([`corner_order`]).

mod apriltag;
mod board;
mod camera_model;
mod compile;
mod fonts;
mod frame;
mod geom;
mod jpeg;
pub mod look;
mod materials;
mod objects;
mod pass;
mod photo;
mod renderer;
mod sample;
mod scene;
mod sensor;
#[cfg(target_arch = "x86_64")]
mod simd;
pub mod testset;
mod texture;
mod truth;
mod view;

pub use apriltag::{TAG36H11_CODES, tag36h11_pattern};
pub use board::{BoardImage, BoardLook, Checkerboard};
pub use camera_model::{CameraModel, Distortion, Intrinsics};
pub use compile::Scene;
pub use fonts::{FONT_DIR, FontError};
pub use look::{Look, LookFactors, LookRanges, Split};
pub use photo::{PHOTO_SIDE, PhotoBank, PhotoError};
pub use renderer::{FrameOptions, Motion, Renderer};
pub use scene::{
    AprilTagParams, BagParams, Distractor, DistractorShape, Lighting, Pattern, PhotoMix, PhotoRef,
    Ranges, SceneParams, Sensor, Shadow, TableKind, TableParams, TagParams, Target,
};
pub use truth::{GroundTruth, corner_order};

/// Version of the renderer's pixels. Datasets and models record it; bump it
/// on any change that alters a rendered pixel for the same inputs.
/// Version 4 added appearance randomisation ([`look`]); scenes without a
/// look render exactly as in version 3.
pub const RENDERER_VERSION: u32 = 4;

/// Why a frame could not be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// The output buffer does not hold W × H × 3 bytes.
    #[error("render buffer holds {got} bytes, expected {expected} (W × H × 3)")]
    BufferSize {
        /// Bytes needed.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// Intrinsics with non-positive focal length or size, or non-finite values.
    #[error("invalid intrinsics {0:?}")]
    InvalidIntrinsics(Intrinsics),
    /// A scene parameter out of its physical range.
    #[error("invalid scene parameter {field} = {value}")]
    InvalidScene {
        /// Which parameter.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The scene names a photo the bank does not hold (or no bank was given).
    #[error("scene {field} names photo {name:?}, which the photo bank does not hold{hint}")]
    MissingPhoto {
        /// Which parameter (`table.photo`, `distractors[i].photo`).
        field: String,
        /// The photo's file name.
        name: String,
        /// " (no photo bank given)" or "".
        hint: &'static str,
    },
    /// A text print's font is missing or not the pinned file.
    #[error("scene {field}: {source}")]
    Font {
        /// Which parameter (`look.print`).
        field: &'static str,
        /// Why.
        source: FontError,
    },
}

/// Render one frame into a fresh buffer (convenience for tools and tests;
/// real-time callers keep a [`Renderer`] and a buffer).
pub fn render_once(
    scene: &SceneParams,
    intrinsics: Intrinsics,
    pose: &nalgebra::Isometry3<f64>,
) -> Result<(Vec<u8>, GroundTruth), RenderError> {
    let mut r = Renderer::new(intrinsics, Distortion::default())?;
    let s = Scene::new(scene)?;
    let mut buf = vec![0u8; 3 * intrinsics.width as usize * intrinsics.height as usize];
    let gt = r.render(&s, pose, &FrameOptions::default(), &mut buf)?;
    Ok((buf, gt))
}

/// A camera pose looking at `target` on the table from `distance` with the
/// optical axis tilted `tilt` from vertical towards azimuth `azimuth`, and
/// rolled by `roll` about the optical axis. With zero roll the image's down
/// direction is world −x (towards the robot base), as on the OMX wrist.
pub fn look_at_pose(
    target: [f64; 3],
    distance: f64,
    tilt: f64,
    azimuth: f64,
    roll: f64,
) -> nalgebra::Isometry3<f64> {
    use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
    let dir = Vector3::new(
        tilt.sin() * azimuth.cos(),
        tilt.sin() * azimuth.sin(),
        tilt.cos(),
    );
    let pos = Vector3::from(target) + dir * distance;
    let z = -dir;
    let yref = Vector3::new(-1.0, 0.0, 0.0);
    let mut y = yref - z * yref.dot(&z);
    if y.norm() < 1e-6 {
        y = Vector3::new(0.0, 1.0, 0.0) - z * z.y;
    }
    let y = y.normalize();
    let x = y.cross(&z);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]))
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
    nalgebra::Isometry3::from_parts(
        Translation3::from(pos),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}
