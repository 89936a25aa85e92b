//! Bring-up calibration: camera intrinsics from checkerboard images, the
//! camera mount by hand-eye calibration (AX = XB), and the table plane.
//!
//! The solvers are OpenCV's (`calib3d`: findChessboardCorners +
//! cornerSubPix, calibrateCamera, solvePnP, calibrateHandEye) through the
//! `opencv` crate: a maintained, widely used implementation rather than a
//! home-made one. This module only converts between the daemon's
//! conventions and OpenCV's:
//!
//! - pixels: the daemon's are continuous (pixel (i, j)'s centre is
//!   (i + 0.5, j + 0.5)); OpenCV puts pixel centres on integers. Detected
//!   corners are shifted by +0.5 px *before* any fit, so every intrinsic
//!   that comes out (u0, v0) is already in the daemon's convention;
//! - poses: `cam_from_board` maps board points into the camera frame
//!   (OpenCV's rvec/tvec of solvePnP, "target2cam"); `base_from_tool` is
//!   forward kinematics; the hand-eye result `tool_from_cam` is
//!   `robot.camera_mount` (OpenCV's "cam2gripper").
//!
//! Submodules: [`board`] (pattern and detection), [`intrinsics`],
//! [`pose`] (board pose, hand-eye, table plane), [`undistort`] (the
//! detector-side corner undistortion), [`sim`] (simulated data with known
//! truth), [`write`](mod@write) (editing the config file in place).

pub mod board;
pub mod intrinsics;
pub mod pose;
pub mod sim;
pub mod undistort;
pub mod write;

pub use board::{BoardSpec, detect_corners};
pub use intrinsics::{IntrinsicsFit, calibrate_intrinsics};
pub use pose::{HandEyeFit, HandEyeMethod, PlaneFit, board_pose, hand_eye, table_plane};
pub use undistort::{UndistortingDetector, lens_from_config};

/// Why a calibration step failed.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// An image could not be decoded.
    #[error("{path}: cannot decode image: {reason}")]
    Image {
        /// The image file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// A command-line or file value is malformed.
    #[error("{what}: {reason}")]
    Invalid {
        /// Which value.
        what: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Too few usable views for the fit.
    #[error("{what}: {found} usable views, need at least {needed}")]
    TooFewViews {
        /// Which fit.
        what: &'static str,
        /// Views with a detected board.
        found: usize,
        /// Minimum.
        needed: usize,
    },
    /// OpenCV reported an error.
    #[error("OpenCV {call}: {message}")]
    OpenCv {
        /// The function called.
        call: &'static str,
        /// OpenCV's message.
        message: String,
    },
    /// The edited config does not validate.
    #[error("{0}")]
    Config(#[from] crate::config::ConfigError),
    /// A renderer error (simulated data).
    #[error("renderer: {0}")]
    Render(#[from] ibvs_sim::render::RenderError),
}

/// `opencv::Error` → [`CalibError::OpenCv`] naming the call.
pub(crate) fn cv(call: &'static str) -> impl FnOnce(opencv::Error) -> CalibError {
    move |e| CalibError::OpenCv {
        call,
        message: e.message,
    }
}
