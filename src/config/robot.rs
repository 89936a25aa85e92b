//! `[robot]`: the arm's kinematic model (paper Table I, standard DH), joint
//! conventions and limits, and where the camera sits on the wrist.

use serde::{Deserialize, Serialize};

use super::check::{Check, arr, arr2, ensure, in_range, per_joint, per_joint_pairs, positive};
use crate::servo::{JointVec, N_JOINTS};

/// One standard-DH row: θᵢ = signᵢ·qᵢ + theta_offset. All four keys are
/// required in a row (a half-written row silently zeroed would be a wrong
/// arm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhRow {
    /// Link length a, metres.
    pub a: f64,
    /// Link twist α, rad.
    pub alpha: f64,
    /// Link offset d, metres.
    pub d: f64,
    /// Constant added to the joint angle, rad.
    pub theta_offset: f64,
}

/// Orientation of the camera in the link-4 (tool) frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Rotation {
    /// Roll, pitch, yaw in rad, fixed axes X then Y then Z (URDF):
    /// R = Rz(yaw)·Ry(pitch)·Rx(roll). `rotation = { rpy = [r, p, y] }`.
    Rpy(#[serde(deserialize_with = "arr")] [f64; 3]),
    /// Rotation matrix, row by row; its columns are the camera's x, y, z
    /// axes in tool coordinates. Must be orthonormal with det +1 (1e-6).
    /// `rotation = { matrix = [[..], [..], [..]] }`.
    Matrix(#[serde(deserialize_with = "arr2")] [[f64; 3]; 3]),
}

impl Rotation {
    /// The rotation as a row-major 3×3 matrix.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        match *self {
            Rotation::Matrix(m) => m,
            Rotation::Rpy([r, p, y]) => {
                let (sr, cr) = r.sin_cos();
                let (sp, cp) = p.sin_cos();
                let (sy, cy) = y.sin_cos();
                [
                    [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                    [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                    [-sp, cp * sr, cp * cr],
                ]
            }
        }
    }
}

/// `[robot.camera_mount]`: the camera's pose in the link-4 frame
/// (T_tool_cam). Camera axes: z forward (optical axis), x right, y down.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraMount {
    /// Camera origin in the tool frame, metres. Default (−0.020, 0.035, 0).
    #[serde(deserialize_with = "arr")]
    pub translation: [f64; 3],
    /// Default: camera z = tool x, camera y = −tool y, camera x = tool z.
    pub rotation: Rotation,
}

impl Default for CameraMount {
    fn default() -> Self {
        CameraMount {
            translation: [-0.020, 0.035, 0.0],
            rotation: Rotation::Matrix([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]),
        }
    }
}

/// `[robot]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// DH table, one `[[robot.dh]]` row per joint (4). Default: paper
    /// Table I (OpenMANIPULATOR-X).
    #[serde(deserialize_with = "per_joint")]
    pub dh: [DhRow; N_JOINTS],
    /// signᵢ in θᵢ = signᵢ·qᵢ + offset, each +1 or −1. Default
    /// (1, −1, −1, −1): ROBOTIS's joints 2–4 pitch down for positive q.
    #[serde(deserialize_with = "per_joint")]
    pub joint_signs: [f64; N_JOINTS],
    /// Calibration added to each servo's reported angle to get q, rad
    /// (q = servo angle + offset; for a horn mounted off by some ticks).
    /// Default 0.
    #[serde(deserialize_with = "per_joint")]
    pub joint_offsets: JointVec,
    /// [min, max] of q per joint, rad. Velocity mode does not enforce
    /// position limits: the daemon does. Default: ROBOTIS URDF, j1 ±π,
    /// j2 [−1.5, 1.5], j3 [−1.5, 1.4], j4 [−1.7, 1.97].
    #[serde(deserialize_with = "per_joint_pairs")]
    pub joint_limits: [[f64; 2]; N_JOINTS],
    /// Hardware speed limit of each joint, rad/s (written to the servos'
    /// Velocity Limit). Default 4.8 (XM430 default of 200 units).
    pub velocity_limit: f64,
    /// Camera pose on the wrist.
    pub camera_mount: CameraMount,
    /// Joint angles `ibvsd home` moves to (position mode, slow profile),
    /// rad. Default (0, −1.05, 0.35, 0.70): ROBOTIS's home pose, the
    /// camera looking down at the table in front of the arm.
    #[serde(deserialize_with = "per_joint")]
    pub home: JointVec,
    /// Joint angles `ibvsd park` moves to before power-off, rad. Default
    /// (0, −1.4, 1.3, 0.3): folded back, the camera clear of the table.
    #[serde(deserialize_with = "per_joint")]
    pub park: JointVec,
    /// Cruise speed of homing/parking moves, rad/s (Profile Velocity).
    /// Default 0.3.
    pub homing_speed: f64,
    /// Acceleration of homing/parking moves, rad/s² (Profile
    /// Acceleration). Default 0.5.
    pub homing_acceleration: f64,
    /// A move has arrived when every joint is this close, rad. Default 0.01.
    pub homing_tolerance_rad: f64,
    /// A move that has not arrived after this many seconds is an error.
    /// Default 30.
    pub homing_timeout_s: f64,
    /// `ibvsd run` first moves to `home` (position mode) before servoing.
    /// Default false.
    pub home_at_start: bool,
}

/// atan(128/24): the elbow offset of the OpenMANIPULATOR-X's link 2.
fn elbow_offset() -> f64 {
    (128.0f64 / 24.0).atan()
}

impl Default for RobotConfig {
    fn default() -> Self {
        let row = |a, alpha, d, theta_offset| DhRow {
            a,
            alpha,
            d,
            theta_offset,
        };
        RobotConfig {
            dh: [
                row(0.0, std::f64::consts::FRAC_PI_2, 0.077, 0.0),
                row(0.130, 0.0, 0.0, elbow_offset()),
                row(0.124, 0.0, 0.0, -elbow_offset()),
                row(0.126, 0.0, 0.0, 0.0),
            ],
            joint_signs: [1.0, -1.0, -1.0, -1.0],
            joint_offsets: [0.0; N_JOINTS],
            joint_limits: [
                [-std::f64::consts::PI, std::f64::consts::PI],
                [-1.5, 1.5],
                [-1.5, 1.4],
                [-1.7, 1.97],
            ],
            velocity_limit: 4.8,
            camera_mount: CameraMount::default(),
            home: [0.0, -1.05, 0.35, 0.70],
            park: [0.0, -1.4, 1.3, 0.3],
            homing_speed: 0.3,
            homing_acceleration: 0.5,
            homing_tolerance_rad: 0.01,
            homing_timeout_s: 30.0,
            home_at_start: false,
        }
    }
}

/// Most a servo's Velocity Limit register can hold (1023 × 0.229 rpm).
pub const MAX_VELOCITY_LIMIT: f64 = 24.5;

impl RobotConfig {
    pub(crate) fn validate(&self) -> Check {
        for (i, row) in self.dh.iter().enumerate() {
            in_range(
                &format!("robot.dh[{i}].alpha"),
                row.alpha,
                -std::f64::consts::TAU,
                std::f64::consts::TAU,
            )?;
            in_range(&format!("robot.dh[{i}].a"), row.a, -2.0, 2.0)?;
            in_range(&format!("robot.dh[{i}].d"), row.d, -2.0, 2.0)?;
        }
        for (i, &s) in self.joint_signs.iter().enumerate() {
            ensure(
                s == 1.0 || s == -1.0,
                &format!("robot.joint_signs[{i}]"),
                || format!("must be 1 or -1, got {s}"),
            )?;
        }
        for (i, &o) in self.joint_offsets.iter().enumerate() {
            in_range(
                &format!("robot.joint_offsets[{i}]"),
                o,
                -std::f64::consts::PI,
                std::f64::consts::PI,
            )?;
        }
        for (i, &[lo, hi]) in self.joint_limits.iter().enumerate() {
            let path = format!("robot.joint_limits[{i}]");
            ensure(lo < hi, &path, || {
                format!("min must be < max, got [{lo}, {hi}]")
            })?;
            ensure(
                lo >= -std::f64::consts::TAU && hi <= std::f64::consts::TAU,
                &path,
                || format!("limits must lie within ±2π rad, got [{lo}, {hi}]"),
            )?;
        }
        positive("robot.velocity_limit", self.velocity_limit, "rad/s")?;
        ensure(
            self.velocity_limit <= MAX_VELOCITY_LIMIT,
            "robot.velocity_limit",
            || {
                format!(
                    "must be <= {MAX_VELOCITY_LIMIT} rad/s (the servo register's maximum), got {}",
                    self.velocity_limit
                )
            },
        )?;
        for (i, &t) in self.camera_mount.translation.iter().enumerate() {
            in_range(
                &format!("robot.camera_mount.translation[{i}]"),
                t,
                -1.0,
                1.0,
            )?;
        }
        if let Rotation::Matrix(m) = self.camera_mount.rotation {
            check_rotation(&m)?;
        }
        // robot.home / robot.park are checked against the limits where they
        // are used (`ibvsd home`), so a config that narrows the limits and
        // never homes stays valid.
        in_range(
            "robot.homing_speed",
            self.homing_speed,
            0.01,
            self.velocity_limit,
        )?;
        in_range(
            "robot.homing_acceleration",
            self.homing_acceleration,
            0.01,
            20.0,
        )?;
        in_range(
            "robot.homing_tolerance_rad",
            self.homing_tolerance_rad,
            0.0015,
            0.2,
        )?;
        in_range("robot.homing_timeout_s", self.homing_timeout_s, 0.1, 600.0)?;
        Ok(())
    }
}

/// Orthonormal with determinant +1, to 1e-6.
fn check_rotation(m: &[[f64; 3]; 3]) -> Check {
    let path = "robot.camera_mount.rotation.matrix";
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| m[k][i] * m[k][j]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            ensure((dot - want).abs() <= 1e-6, path, || {
                format!("is not orthonormal: column {i} · column {j} = {dot}, want {want}")
            })?;
        }
    }
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    ensure(det > 0.0, path, || {
        format!("has determinant {det}: a reflection, not a rotation")
    })
}
