//! Board pose (solvePnP), hand-eye calibration (calibrateHandEye, AX = XB)
//! and the table plane from a board lying on it.

use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Vector, no_array};
use opencv::prelude::*;
use serde::Serialize;

use super::board::BoardSpec;
use super::intrinsics::camera_mats;
use super::{CalibError, cv};
use crate::kinematics::Pose;

/// A calibrated pinhole camera with distortion, continuous pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraParams {
    /// fx, fy, u0, v0, px.
    pub k: [f64; 4],
    /// OpenCV-order distortion (0, 4, 5 or 8 values).
    pub distortion: Vec<f64>,
}

impl CameraParams {
    /// From the config's `[camera.intrinsics]`.
    pub fn from_config(k: &crate::config::Intrinsics) -> Self {
        Self {
            k: [k.fx, k.fy, k.u0, k.v0],
            distortion: k.distortion.clone().unwrap_or_default(),
        }
    }
}

/// The board's pose in the camera frame (board points → camera frame) from
/// its detected corners, and the RMS reprojection error of that pose, px.
pub fn board_pose(
    corners: &[[f64; 2]],
    board: &BoardSpec,
    camera: &CameraParams,
) -> Result<(Pose, f64), CalibError> {
    if corners.len() != board.len() {
        return Err(CalibError::Invalid {
            what: "board corners".into(),
            reason: format!("{} corners, the board has {}", corners.len(), board.len()),
        });
    }
    let obj: Vector<Point3f> = board
        .object_points()
        .iter()
        .map(|p| Point3f::new(p[0] as f32, p[1] as f32, p[2] as f32))
        .collect();
    let img: Vector<Point2f> = corners
        .iter()
        .map(|c| Point2f::new(c[0] as f32, c[1] as f32))
        .collect();
    let [fx, fy, u0, v0] = camera.k;
    let (k, d) = camera_mats(fx, fy, u0, v0, &camera.distortion)?;
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let ok = calib3d::solve_pnp(
        &obj,
        &img,
        &k,
        &d,
        &mut rvec,
        &mut tvec,
        false,
        calib3d::SOLVEPNP_ITERATIVE,
    )
    .map_err(cv("solvePnP"))?;
    if !ok {
        return Err(CalibError::Invalid {
            what: "board pose".into(),
            reason: "solvePnP found no pose".into(),
        });
    }
    let mut proj = Vector::<Point2f>::new();
    calib3d::project_points(&obj, &rvec, &tvec, &k, &d, &mut proj, &mut no_array(), 0.0)
        .map_err(cv("projectPoints"))?;
    let sq: f64 = proj
        .iter()
        .zip(corners)
        .map(|(p, c)| (f64::from(p.x) - c[0]).powi(2) + (f64::from(p.y) - c[1]).powi(2))
        .sum();
    let rms = (sq / corners.len() as f64).sqrt();
    Ok((pose_from_rt(&rvec, &tvec)?, rms))
}

/// rvec (Rodrigues) + tvec → pose.
fn pose_from_rt(rvec: &Mat, tvec: &Mat) -> Result<Pose, CalibError> {
    let mut r = Mat::default();
    calib3d::rodrigues(rvec, &mut r, &mut no_array()).map_err(cv("Rodrigues"))?;
    rt_to_pose(&r, tvec)
}

/// 3×3 rotation Mat + 3×1 translation Mat → pose.
fn rt_to_pose(r: &Mat, t: &Mat) -> Result<Pose, CalibError> {
    let at = |m: &Mat, i: i32, j: i32| m.at_2d::<f64>(i, j).copied().map_err(cv("Mat::at_2d"));
    let mut m = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            m[(i, j)] = at(r, i as i32, j as i32)?;
        }
    }
    let tv = Vector3::new(at(t, 0, 0)?, at(t, 1, 0)?, at(t, 2, 0)?);
    // Re-orthonormalise (the solvers return rotations to ~1e-9).
    let q = UnitQuaternion::from_matrix(&m);
    Ok(Pose::from_parts(
        Translation3::from(tv),
        q.to_rotation_matrix(),
    ))
}

/// Pose → (3×3 rotation Mat, 3×1 translation Mat).
fn pose_to_rt(p: &Pose) -> Result<(Mat, Mat), CalibError> {
    let m = p.rotation.matrix();
    let rows: Vec<[f64; 3]> = (0..3).map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]).collect();
    let r = Mat::from_slice_2d(&rows).map_err(cv("Mat::from_slice_2d"))?;
    let t = p.translation.vector;
    let t = Mat::from_slice_2d(&[[t.x], [t.y], [t.z]]).map_err(cv("Mat::from_slice_2d"))?;
    Ok((r, t))
}

/// OpenCV's hand-eye solvers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum HandEyeMethod {
    /// Tsai & Lenz 1989.
    Tsai,
    /// Park & Martin 1994.
    Park,
    /// Daniilidis 1999 (dual quaternions).
    Daniilidis,
}

impl HandEyeMethod {
    /// Parse `tsai`, `park` or `daniilidis`.
    pub fn parse(s: &str) -> Result<Self, CalibError> {
        match s {
            "tsai" => Ok(Self::Tsai),
            "park" => Ok(Self::Park),
            "daniilidis" => Ok(Self::Daniilidis),
            _ => Err(CalibError::Invalid {
                what: format!("--method {s}"),
                reason: "use tsai, park or daniilidis".into(),
            }),
        }
    }

    fn cv(self) -> calib3d::HandEyeCalibrationMethod {
        match self {
            Self::Tsai => calib3d::HandEyeCalibrationMethod::CALIB_HAND_EYE_TSAI,
            Self::Park => calib3d::HandEyeCalibrationMethod::CALIB_HAND_EYE_PARK,
            Self::Daniilidis => calib3d::HandEyeCalibrationMethod::CALIB_HAND_EYE_DANIILIDIS,
        }
    }
}

/// The hand-eye result and how well the data agree with it.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEyeFit {
    /// The camera's pose in the tool (link-4) frame: `robot.camera_mount`.
    pub tool_from_cam: Pose,
    /// The fixed board's pose in the base frame, averaged over the views.
    pub base_from_board: Pose,
    /// Per view: how far base_from_tool · X · cam_from_board puts the
    /// board from the average, translation mm and rotation deg. For a
    /// correct X these are the measurement noise.
    pub residuals: Vec<(f64, f64)>,
}

impl HandEyeFit {
    /// RMS of the translation residuals, mm, and of the rotation ones, deg.
    pub fn rms(&self) -> (f64, f64) {
        let n = self.residuals.len().max(1) as f64;
        let t = self.residuals.iter().map(|r| r.0 * r.0).sum::<f64>() / n;
        let a = self.residuals.iter().map(|r| r.1 * r.1).sum::<f64>() / n;
        (t.sqrt(), a.sqrt())
    }
}

/// Fewest poses for a hand-eye solve (two motions with non-parallel axes
/// need three poses; more average the noise down).
pub const MIN_POSES: usize = 3;

/// Solve AX = XB for the camera mount from pairs (forward kinematics of
/// the tool, board pose seen by the camera) of a board that stayed put.
pub fn hand_eye(
    base_from_tool: &[Pose],
    cam_from_board: &[Pose],
    method: HandEyeMethod,
) -> Result<HandEyeFit, CalibError> {
    if base_from_tool.len() != cam_from_board.len() {
        return Err(CalibError::Invalid {
            what: "hand-eye data".into(),
            reason: format!(
                "{} arm poses but {} board poses",
                base_from_tool.len(),
                cam_from_board.len()
            ),
        });
    }
    if base_from_tool.len() < MIN_POSES {
        return Err(CalibError::TooFewViews {
            what: "hand-eye calibration",
            found: base_from_tool.len(),
            needed: MIN_POSES,
        });
    }
    let mut rg = Vector::<Mat>::new();
    let mut tg = Vector::<Mat>::new();
    let mut rt = Vector::<Mat>::new();
    let mut tt = Vector::<Mat>::new();
    for (a, b) in base_from_tool.iter().zip(cam_from_board) {
        let (r, t) = pose_to_rt(a)?;
        rg.push(r);
        tg.push(t);
        let (r, t) = pose_to_rt(b)?;
        rt.push(r);
        tt.push(t);
    }
    let mut r = Mat::default();
    let mut t = Mat::default();
    calib3d::calibrate_hand_eye(&rg, &tg, &rt, &tt, &mut r, &mut t, method.cv())
        .map_err(cv("calibrateHandEye"))?;
    let x = rt_to_pose(&r, &t)?;
    if !x.translation.vector.iter().all(|v| v.is_finite()) {
        return Err(CalibError::Invalid {
            what: "hand-eye".into(),
            reason: "the solver returned a non-finite mount: the poses do not rotate the \
                     camera enough (vary joints 1 and 4 more)"
                .into(),
        });
    }
    let boards: Vec<Pose> = base_from_tool
        .iter()
        .zip(cam_from_board)
        .map(|(a, b)| a * x * b)
        .collect();
    let base_from_board = mean_pose(&boards);
    let residuals = boards
        .iter()
        .map(|b| {
            let dt = (b.translation.vector - base_from_board.translation.vector).norm() * 1e3;
            let da = (b.rotation.inverse() * base_from_board.rotation)
                .angle()
                .to_degrees();
            (dt, da)
        })
        .collect();
    Ok(HandEyeFit {
        tool_from_cam: x,
        base_from_board,
        residuals,
    })
}

/// Average of poses that are close to each other: mean translation, and
/// the rotation the mean rotation vector about the first one gives.
pub fn mean_pose(poses: &[Pose]) -> Pose {
    let Some(first) = poses.first() else {
        return Pose::identity();
    };
    let n = poses.len() as f64;
    let t = poses
        .iter()
        .map(|p| p.translation.vector)
        .fold(Vector3::zeros(), |a, b| a + b)
        / n;
    let w = poses
        .iter()
        .map(|p| (first.rotation.inverse() * p.rotation).scaled_axis())
        .fold(Vector3::zeros(), |a, b| a + b)
        / n;
    Pose::from_parts(
        Translation3::from(t),
        first.rotation * Rotation3::from_scaled_axis(w),
    )
}

/// A plane n·p = offset in the base frame (n unit, pointing up).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlaneFit {
    /// Unit normal, base frame, z component ≥ 0.
    pub normal: [f64; 3],
    /// Offset along the normal, m.
    pub offset: f64,
    /// Angle between the normal and the base z axis, deg.
    pub tilt_deg: f64,
}

/// The table plane from the pose of a board lying flat on it
/// (`base_from_board` = forward kinematics · mount · solvePnP), lowered by
/// the board's thickness.
pub fn table_plane(base_from_board: &Pose, board_thickness: f64) -> PlaneFit {
    let mut n = base_from_board.rotation * Vector3::z();
    if n.z < 0.0 {
        n = -n;
    }
    let offset = n.dot(&base_from_board.translation.vector) - board_thickness;
    PlaneFit {
        normal: [n.x, n.y, n.z],
        offset,
        tilt_deg: n.z.clamp(-1.0, 1.0).acos().to_degrees(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(t: [f64; 3], axis: [f64; 3]) -> Pose {
        Pose::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            Rotation3::from_scaled_axis(Vector3::from(axis)),
        )
    }

    #[test]
    fn hand_eye_recovers_an_exact_mount() {
        let x = pose([-0.02, 0.035, 0.01], [0.1, -1.5, 0.2]);
        let board = pose([0.3, 0.05, 0.0], [3.1, 0.0, 0.1]);
        let tools: Vec<Pose> = (0..8)
            .map(|i| {
                let f = i as f64;
                pose(
                    [0.2 + 0.01 * f, 0.02 * (f - 4.0), 0.2 - 0.005 * f],
                    [
                        0.3 * (f * 0.7).sin(),
                        0.4 * (f * 1.3).cos(),
                        0.5 * (f * 0.4).sin(),
                    ],
                )
            })
            .collect();
        let seen: Vec<Pose> = tools.iter().map(|t| (t * x).inverse() * board).collect();
        for m in [
            HandEyeMethod::Tsai,
            HandEyeMethod::Park,
            HandEyeMethod::Daniilidis,
        ] {
            let fit = hand_eye(&tools, &seen, m).unwrap();
            let dt = (fit.tool_from_cam.translation.vector - x.translation.vector).norm();
            let da = (fit.tool_from_cam.rotation.inverse() * x.rotation).angle();
            assert!(dt < 1e-6 && da < 1e-6, "{m:?}: {dt} {da}");
            assert!(fit.rms().0 < 1e-3);
        }
        assert!(hand_eye(&tools[..2], &seen[..2], HandEyeMethod::Tsai).is_err());
        assert!(hand_eye(&tools, &seen[..3], HandEyeMethod::Tsai).is_err());
    }

    #[test]
    fn plane_of_a_board_face_down_on_a_raised_table() {
        // Board frame z points into the table (as seen from above).
        let b = pose([0.3, 0.0, 0.02], [std::f64::consts::PI, 0.0, 0.0]);
        let p = table_plane(&b, 0.003);
        assert!((p.normal[2] - 1.0).abs() < 1e-12);
        assert!((p.offset - 0.017).abs() < 1e-12);
        assert!(p.tilt_deg < 1e-6);
    }
}
