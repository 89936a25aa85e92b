//! Intrinsic calibration: OpenCV's calibrateCamera (Zhang's method with
//! Levenberg–Marquardt refinement) over every view with a detected board.

use ibvs_core::camera::Intrinsics;
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use serde::Serialize;

use super::board::BoardSpec;
use super::{CalibError, cv};

/// Fewest views calibrateCamera is given (each view adds 6 unknowns; with
/// 9 intrinsics a handful of varied views is the minimum, 15–25 is good).
pub const MIN_VIEWS: usize = 5;

/// The fitted camera.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IntrinsicsFit {
    /// The pinhole part (fx, fy, u0, v0 in px, continuous convention) for
    /// the image size of the fit; written at the top level of the JSON.
    #[serde(flatten)]
    pub camera: Intrinsics,
    /// k1, k2, p1, p2, k3 (OpenCV order).
    pub distortion: [f64; 5],
    /// RMS reprojection error over every corner of every view, px.
    pub rms_px: f64,
    /// RMS reprojection error per view used, px, in input order.
    pub per_view_rms_px: Vec<f64>,
    /// One-sigma uncertainty of fx, fy, u0, v0 from the fit, px.
    pub std_dev_px: [f64; 4],
}

/// Fit intrinsics and distortion (k1, k2, p1, p2, k3) to `views` (corners
/// of `board` in continuous pixels, as [`super::detect_corners`] returns
/// them) of a `width × height` camera.
pub fn calibrate_intrinsics(
    views: &[Vec<[f64; 2]>],
    board: &BoardSpec,
    width: u32,
    height: u32,
) -> Result<IntrinsicsFit, CalibError> {
    if views.len() < MIN_VIEWS {
        return Err(CalibError::TooFewViews {
            what: "intrinsic calibration",
            found: views.len(),
            needed: MIN_VIEWS,
        });
    }
    let obj: Vector<Point3f> = board
        .object_points()
        .iter()
        .map(|p| Point3f::new(p[0] as f32, p[1] as f32, p[2] as f32))
        .collect();
    let mut object_points = Vector::<Vector<Point3f>>::new();
    let mut image_points = Vector::<Vector<Point2f>>::new();
    for (i, v) in views.iter().enumerate() {
        if v.len() != board.len() {
            return Err(CalibError::Invalid {
                what: format!("view {i}"),
                reason: format!("{} corners, the board has {}", v.len(), board.len()),
            });
        }
        object_points.push(obj.clone());
        image_points.push(
            v.iter()
                .map(|c| Point2f::new(c[0] as f32, c[1] as f32))
                .collect(),
        );
    }
    let mut k = Mat::default();
    let mut d = Mat::default();
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let mut std_in = Mat::default();
    let mut std_ex = Mat::default();
    let mut per_view = Mat::default();
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        200,
        1e-12,
    )
    .map_err(cv("TermCriteria"))?;
    let rms = calib3d::calibrate_camera_extended(
        &object_points,
        &image_points,
        Size::new(width as i32, height as i32),
        &mut k,
        &mut d,
        &mut rvecs,
        &mut tvecs,
        &mut std_in,
        &mut std_ex,
        &mut per_view,
        0,
        criteria,
    )
    .map_err(cv("calibrateCamera"))?;
    let at = |m: &Mat, r: i32, c: i32| -> Result<f64, CalibError> {
        m.at_2d::<f64>(r, c).copied().map_err(cv("Mat::at_2d"))
    };
    let flat = |m: &Mat, i: i32| -> Result<f64, CalibError> {
        m.at::<f64>(i).copied().map_err(cv("Mat::at"))
    };
    let mut distortion = [0.0; 5];
    for (i, v) in distortion.iter_mut().enumerate() {
        *v = flat(&d, i as i32)?;
    }
    let per_view_rms_px = (0..views.len() as i32)
        .map(|i| flat(&per_view, i))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(IntrinsicsFit {
        camera: Intrinsics {
            fx: at(&k, 0, 0)?,
            fy: at(&k, 1, 1)?,
            u0: at(&k, 0, 2)?,
            v0: at(&k, 1, 2)?,
            width,
            height,
        },
        distortion,
        rms_px: rms,
        per_view_rms_px,
        std_dev_px: [
            flat(&std_in, 0)?,
            flat(&std_in, 1)?,
            flat(&std_in, 2)?,
            flat(&std_in, 3)?,
        ],
    })
}

/// Camera matrix and distortion as OpenCV Mats (for solvePnP).
pub(crate) fn camera_mats(
    fx: f64,
    fy: f64,
    u0: f64,
    v0: f64,
    distortion: &[f64],
) -> Result<(Mat, Mat), CalibError> {
    let k = Mat::from_slice_2d(&[[fx, 0.0, u0], [0.0, fy, v0], [0.0, 0.0, 1.0]])
        .map_err(cv("Mat::from_slice_2d"))?;
    let d = Mat::from_slice(distortion)
        .map_err(cv("Mat::from_slice"))?
        .try_clone()
        .map_err(cv("Mat::clone"))?;
    Ok((k, d))
}
