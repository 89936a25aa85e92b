//! Simulated calibration data with known truth: checkerboard views for the
//! intrinsic fit and arm poses viewing a fixed board for the hand-eye fit,
//! rendered by `ibvs-sim`'s board renderer through its distortion model.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use ibvs_sim::render::{BoardImage, BoardLook, CameraModel, Distortion, Intrinsics};

use super::CalibError;
use super::board::BoardSpec;
use crate::kinematics::{Arm, OMX_JOINTS, Pose};

/// The simulated lens: the ZED mini's intrinsics (DESIGN.md) at 1280×720
/// with a typical wide-angle barrel distortion.
pub fn sim_lens() -> CameraModel {
    CameraModel {
        intrinsics: Intrinsics::zed_mini_720p(),
        distortion: Distortion {
            k1: -0.12,
            k2: 0.035,
            p1: 0.0008,
            p2: -0.0005,
            k3: -0.004,
            ..Distortion::default()
        },
    }
}

/// Pixel margin every board corner keeps from the image border in the
/// generated views (the detector needs the whole pattern).
const EDGE_MARGIN_PX: f64 = 25.0;

/// `n` varied board poses (board → camera) for an intrinsic calibration:
/// distance 0.3–0.6 m, tilts up to ±40°, roll ±20°, the board anywhere in
/// the image (views near the corners constrain the distortion).
pub fn intrinsic_views(
    board: &BoardSpec,
    model: &CameraModel,
    n: usize,
    seed: u64,
) -> Vec<Isometry3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let k = model.intrinsics;
    let centre = Vector3::new(
        f64::from(board.cols - 1) * board.square / 2.0,
        f64::from(board.rows - 1) * board.square / 2.0,
        0.0,
    );
    let mut out = Vec::with_capacity(n);
    let mut tries = 0;
    while out.len() < n && tries < 100_000 {
        tries += 1;
        let u = rng.random_range(0.15..0.85) * f64::from(k.width);
        let v = rng.random_range(0.15..0.85) * f64::from(k.height);
        let z = rng.random_range(0.3..0.6);
        let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), rng.random_range(-0.35..0.35))
            * Rotation3::from_axis_angle(&Vector3::y_axis(), rng.random_range(-0.7..0.7))
            * Rotation3::from_axis_angle(&Vector3::x_axis(), rng.random_range(-0.7..0.7));
        let c = model.pixel_ray(u, v) * z;
        let t = c - rot * centre;
        let pose = Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_rotation_matrix(&rot),
        );
        if corners_inside(board, model, &pose) {
            out.push(pose);
        }
    }
    out
}

fn corners_inside(board: &BoardSpec, model: &CameraModel, cam_from_board: &Isometry3<f64>) -> bool {
    let k = model.intrinsics;
    board.object_points().iter().all(|p| {
        let pc = cam_from_board * nalgebra::Point3::from(Vector3::from(*p));
        model.project(&pc.coords).is_some_and(|[u, v]| {
            u > EDGE_MARGIN_PX
                && v > EDGE_MARGIN_PX
                && u < f64::from(k.width) - EDGE_MARGIN_PX
                && v < f64::from(k.height) - EDGE_MARGIN_PX
        })
    })
}

/// Render one view with sensor noise and defocus (`seed` picks the noise).
pub fn render_view(
    board: &BoardSpec,
    model: &CameraModel,
    cam_from_board: &Isometry3<f64>,
    seed: u64,
) -> Result<BoardImage, CalibError> {
    let look = BoardLook {
        seed,
        ..BoardLook::default()
    };
    Ok(board.sim_board().render(model, cam_from_board, &look)?)
}

/// The hand-eye set-up: a board lying on the table in front of the arm
/// (board frame: x along base −y, y along base −x, so its first corner is
/// at the image's top-left from the OMX wrist), its pattern centred at
/// `centre` on z = 0.
pub fn table_board(board: &BoardSpec, centre: [f64; 2]) -> Pose {
    let r = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, -1.0, 0.0, //
        -1.0, 0.0, 0.0, //
        0.0, 0.0, -1.0,
    ));
    let half = Vector3::new(
        f64::from(board.cols - 1) * board.square / 2.0,
        f64::from(board.rows - 1) * board.square / 2.0,
        0.0,
    );
    let t = Vector3::new(centre[0], centre[1], 0.0) - r * half;
    Pose::from_parts(Translation3::from(t), r)
}

/// A mount a little off the design default (a real bracket is never
/// exact): what the simulated hand-eye calibration must recover.
pub fn true_mount() -> Pose {
    let default = *crate::kinematics::CameraMount::default().pose();
    let tweak = Rotation3::from_euler_angles(0.02, -0.03, 0.015);
    Pose::from_parts(
        Translation3::new(-0.017, 0.038, 0.004),
        default.rotation * tweak,
    )
}

/// One recorded hand-eye pose: joint readings (as the servos report
/// them: whole ticks) and the camera's board image there.
#[derive(Debug, Clone)]
pub struct HandEyeSample {
    /// Joint angles read from the servos, rad (ROBOTIS convention).
    pub q: [f64; OMX_JOINTS],
    /// The camera's image.
    pub image: BoardImage,
}

/// Joint poses from which the camera sees the whole board, varied in
/// every joint (hand-eye needs rotations about non-parallel axes), and
/// the images there. `arm` carries the true mount.
pub fn hand_eye_samples(
    arm: &Arm<OMX_JOINTS>,
    base_from_board: &Pose,
    board: &BoardSpec,
    model: &CameraModel,
    n: usize,
    seed: u64,
) -> Result<Vec<HandEyeSample>, CalibError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tick = std::f64::consts::TAU / 4096.0;
    let mut out = Vec::with_capacity(n);
    let mut tries = 0;
    while out.len() < n && tries < 100_000 {
        tries += 1;
        let q = [
            rng.random_range(-0.35..0.35),
            rng.random_range(-0.35..0.25),
            rng.random_range(-0.7..0.1),
            rng.random_range(0.9..1.9),
        ];
        let cam = crate::config::to_isometry(&arm.camera_pose(&q));
        let base_board = crate::config::to_isometry(base_from_board);
        let cam_from_board = cam.inverse() * base_board;
        let depth = cam_from_board.translation.vector.z;
        if !(0.12..0.5).contains(&depth) || !corners_inside(board, model, &cam_from_board) {
            continue;
        }
        // Keep the board's first corner top-left (see detect_corners).
        let img = render_view(board, model, &cam_from_board, seed ^ (out.len() as u64 + 1))?;
        let (Some(Some(a)), Some(Some(b))) = (img.corners.first(), img.corners.last()) else {
            continue;
        };
        if a[0] + a[1] > b[0] + b[1] - 100.0 {
            continue;
        }
        let reading = q.map(|v| (v / tick).round() * tick);
        out.push(HandEyeSample {
            q: reading,
            image: img,
        });
    }
    Ok(out)
}
