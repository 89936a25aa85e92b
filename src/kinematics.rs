//! Standard-DH kinematics of a serial arm with an eye-in-hand camera.
//!
//! Conventions (DESIGN.md, paper Table I): standard DH, `θᵢ = signᵢ·qᵢ +
//! offsetᵢ` where `qᵢ` is the servo angle in the ROBOTIS convention; twists
//! are `(v; ω)`, linear first; the camera frame has z forward, x right, y
//! down. Everything here is const-generic over the joint count `N`, so the
//! 4-joint hot path uses fixed-size nalgebra types and never allocates;
//! any other chain length works the same way.

use nalgebra::{Matrix3, Rotation3, SMatrix, Translation3, Vector3};
use thiserror::Error;

/// A rigid transform (rotation matrix + translation).
pub use ibvs_core::camera::Pose;

/// Number of joints of the OpenMANIPULATOR-X arm (the gripper is not a joint).
pub const OMX_JOINTS: usize = 4;

/// What was wrong with a kinematic description or a joint vector.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum KinematicsError {
    /// A DH parameter is NaN or infinite.
    #[error("DH row {row}: parameter `{name}` = {value} is not finite")]
    NonFiniteDh {
        row: usize,
        name: &'static str,
        value: f64,
    },
    /// A joint sign is neither +1 nor −1.
    #[error("joint {joint}: sign {value} must be +1 or -1")]
    BadSign { joint: usize, value: f64 },
    /// Slices of the wrong length were given for an `N`-joint chain.
    #[error("{what}: expected {expected} entries, got {got}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// The camera mount rotation is not a proper rotation matrix.
    #[error("camera mount rotation is not orthonormal with det +1 (error {error:e})")]
    BadRotation { error: f64 },
    /// The camera mount translation is not finite.
    #[error("camera mount translation {0:?} is not finite")]
    BadTranslation([f64; 3]),
    /// A joint limit pair is inverted or not finite, or a speed limit is not positive.
    #[error("joint {joint}: limits lower {lower} / upper {upper} / speed {speed} invalid")]
    BadLimits {
        joint: usize,
        lower: f64,
        upper: f64,
        speed: f64,
    },
    /// A joint value is outside its limits.
    #[error("joint {joint}: q = {value} outside [{lower}, {upper}]")]
    OutOfLimits {
        joint: usize,
        value: f64,
        lower: f64,
        upper: f64,
    },
    /// A joint value is NaN or infinite.
    #[error("joint {joint}: q = {value} is not finite")]
    NonFiniteJoint { joint: usize, value: f64 },
}

/// One row of a standard Denavit–Hartenberg table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhRow {
    /// Link length along xᵢ (m).
    pub a: f64,
    /// Link twist about xᵢ (rad).
    pub alpha: f64,
    /// Link offset along zᵢ₋₁ (m).
    pub d: f64,
    /// Constant added to the joint angle (rad).
    pub theta_offset: f64,
}

impl DhRow {
    /// The standard-DH link transform `Rot_z(θ) Trans_z(d) Trans_x(a) Rot_x(α)`.
    pub fn transform(&self, theta: f64) -> Pose {
        let (st, ct) = theta.sin_cos();
        let (sa, ca) = self.alpha.sin_cos();
        let r = Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca);
        Pose::from_parts(
            Translation3::new(self.a * ct, self.a * st, self.d),
            Rotation3::from_matrix_unchecked(r),
        )
    }

    fn validate(&self, row: usize) -> Result<(), KinematicsError> {
        for (name, value) in [
            ("a", self.a),
            ("alpha", self.alpha),
            ("d", self.d),
            ("theta_offset", self.theta_offset),
        ] {
            if !value.is_finite() {
                return Err(KinematicsError::NonFiniteDh { row, name, value });
            }
        }
        Ok(())
    }
}

/// A serial chain of `N` revolute joints in standard DH, with the sign that
/// maps each servo angle onto its DH angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain<const N: usize> {
    rows: [DhRow; N],
    signs: [f64; N],
}

impl<const N: usize> Chain<N> {
    /// Build a chain; every parameter must be finite and every sign ±1.
    pub fn new(rows: [DhRow; N], signs: [f64; N]) -> Result<Self, KinematicsError> {
        for (i, r) in rows.iter().enumerate() {
            r.validate(i)?;
        }
        for (joint, &value) in signs.iter().enumerate() {
            if value != 1.0 && value != -1.0 {
                return Err(KinematicsError::BadSign { joint, value });
            }
        }
        Ok(Self { rows, signs })
    }

    /// Build from slices (e.g. a parsed config table), checking the length.
    pub fn from_slices(rows: &[DhRow], signs: &[f64]) -> Result<Self, KinematicsError> {
        let rows: [DhRow; N] = rows.try_into().map_err(|_| KinematicsError::Length {
            what: "DH rows",
            expected: N,
            got: rows.len(),
        })?;
        let signs: [f64; N] = signs.try_into().map_err(|_| KinematicsError::Length {
            what: "joint signs",
            expected: N,
            got: signs.len(),
        })?;
        Self::new(rows, signs)
    }

    /// The DH table.
    pub fn rows(&self) -> &[DhRow; N] {
        &self.rows
    }

    /// The joint signs.
    pub fn signs(&self) -> &[f64; N] {
        &self.signs
    }

    /// DH angle of joint `i` for servo angle `q`.
    #[inline]
    pub fn theta(&self, i: usize, q: f64) -> f64 {
        self.signs[i] * q + self.rows[i].theta_offset
    }

    /// Frames 1..=N in the base frame (frame 0 is the identity).
    pub fn frames(&self, q: &[f64; N]) -> [Pose; N] {
        let mut out = [Pose::identity(); N];
        let mut t = Pose::identity();
        for i in 0..N {
            t *= self.rows[i].transform(self.theta(i, q[i]));
            out[i] = t;
        }
        out
    }

    /// Pose of the last link frame (the tool frame) in the base frame.
    pub fn forward(&self, q: &[f64; N]) -> Pose {
        let mut t = Pose::identity();
        for (i, &qi) in q.iter().enumerate() {
            t *= self.rows[i].transform(self.theta(i, qi));
        }
        t
    }

    /// Base-frame geometric Jacobian (6×N, linear rows first) of the tool
    /// origin with respect to the *servo* angles: column i is
    /// `signᵢ·[zᵢ₋₁ × (p − pᵢ₋₁); zᵢ₋₁]`.
    pub fn jacobian_base(&self, q: &[f64; N]) -> SMatrix<f64, 6, N> {
        let frames = self.frames(q);
        let p = frames[N - 1].translation.vector;
        let mut j = SMatrix::<f64, 6, N>::zeros();
        for i in 0..N {
            let (z, o) = if i == 0 {
                (Vector3::z(), Vector3::zeros())
            } else {
                (
                    frames[i - 1].rotation.matrix().column(2).into_owned(),
                    frames[i - 1].translation.vector,
                )
            };
            let lin = z.cross(&(p - o)) * self.signs[i];
            let ang = z * self.signs[i];
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&ang);
        }
        j
    }
}

impl Chain<OMX_JOINTS> {
    /// OpenMANIPULATOR-X, paper Table I, ROBOTIS signs `(1, −1, −1, −1)`
    /// (joints 2–4 positive pitch the arm down), as in the reference vectors.
    pub fn open_manipulator_x() -> Self {
        let off = (128.0f64 / 24.0).atan();
        let h = std::f64::consts::FRAC_PI_2;
        Self {
            rows: [
                DhRow {
                    a: 0.0,
                    alpha: h,
                    d: 0.077,
                    theta_offset: 0.0,
                },
                DhRow {
                    a: 0.130,
                    alpha: 0.0,
                    d: 0.0,
                    theta_offset: off,
                },
                DhRow {
                    a: 0.124,
                    alpha: 0.0,
                    d: 0.0,
                    theta_offset: -off,
                },
                DhRow {
                    a: 0.126,
                    alpha: 0.0,
                    d: 0.0,
                    theta_offset: 0.0,
                },
            ],
            signs: [1.0, -1.0, -1.0, -1.0],
        }
    }
}

/// Camera pose in the last link (tool) frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMount {
    tool_cam: Pose,
}

impl CameraMount {
    /// Mount from a rotation (columns: camera axes in tool axes) and the
    /// camera origin in the tool frame (m). The rotation must be proper
    /// orthonormal to 1e-6.
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Result<Self, KinematicsError> {
        if !translation.iter().all(|x| x.is_finite()) {
            return Err(KinematicsError::BadTranslation([
                translation.x,
                translation.y,
                translation.z,
            ]));
        }
        let err = (rotation.transpose() * rotation - Matrix3::identity())
            .abs()
            .max()
            + (rotation.determinant() - 1.0).abs();
        if err.is_nan() || err >= 1e-6 {
            return Err(KinematicsError::BadRotation { error: err });
        }
        Ok(Self {
            tool_cam: Pose::from_parts(
                Translation3::from(translation),
                Rotation3::from_matrix_unchecked(rotation),
            ),
        })
    }

    /// Mount from a row-major homogeneous 4×4 (last row ignored).
    pub fn from_homogeneous(m: &[[f64; 4]; 4]) -> Result<Self, KinematicsError> {
        let r = Matrix3::new(
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        );
        Self::new(r, Vector3::new(m[0][3], m[1][3], m[2][3]))
    }

    /// The camera pose in the tool frame.
    pub fn pose(&self) -> &Pose {
        &self.tool_cam
    }
}

impl Default for CameraMount {
    /// DESIGN.md: camera z = tool x, camera y = −tool y, camera x = tool z,
    /// origin (−0.020, 0.035, 0) m in the tool frame.
    fn default() -> Self {
        Self {
            tool_cam: Pose::from_parts(
                Translation3::new(-0.020, 0.035, 0.0),
                Rotation3::from_matrix_unchecked(Matrix3::new(
                    0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0, 0.0,
                )),
            ),
        }
    }
}

/// Tool and camera poses in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmPose {
    /// Last link frame.
    pub tool: Pose,
    /// Camera frame (z forward, x right, y down).
    pub camera: Pose,
}

/// A chain with a camera on its last link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arm<const N: usize> {
    /// The kinematic chain.
    pub chain: Chain<N>,
    /// Where the camera sits on the last link.
    pub mount: CameraMount,
}

impl Arm<OMX_JOINTS> {
    /// OpenMANIPULATOR-X with the default camera mount.
    pub fn open_manipulator_x() -> Self {
        Self {
            chain: Chain::open_manipulator_x(),
            mount: CameraMount::default(),
        }
    }
}

impl<const N: usize> Arm<N> {
    /// Tool and camera poses in the base frame.
    pub fn forward(&self, q: &[f64; N]) -> ArmPose {
        let tool = self.chain.forward(q);
        ArmPose {
            tool,
            camera: tool * self.mount.tool_cam,
        }
    }

    /// Camera pose in the base frame.
    pub fn camera_pose(&self, q: &[f64; N]) -> Pose {
        self.forward(q).camera
    }

    /// Base-frame geometric Jacobian of the tool origin (see [`Chain::jacobian_base`]).
    pub fn jacobian_base(&self, q: &[f64; N]) -> SMatrix<f64, 6, N> {
        self.chain.jacobian_base(q)
    }

    /// Jacobian mapping q̇ to the camera-origin twist in camera axes:
    /// `J = [[Rcᵀ, −Rcᵀ[r]×], [0, Rcᵀ]]·J0`, with `r` the lever arm from the
    /// tool origin to the camera in base axes. The paper's `[[Rc,0],[0,Rc]]`
    /// omits the lever arm and uses the wrong direction of the rotation.
    pub fn jacobian_camera(&self, q: &[f64; N]) -> SMatrix<f64, 6, N> {
        let (j0, pose) = self.jacobians(q);
        self.camera_from_base(&j0, &pose)
    }

    /// FK and the base Jacobian in one pass (the hot path needs both).
    pub fn jacobians(&self, q: &[f64; N]) -> (SMatrix<f64, 6, N>, ArmPose) {
        let j0 = self.chain.jacobian_base(q);
        (j0, self.forward(q))
    }

    /// Turn a base-frame tool Jacobian into the camera-frame one at `pose`.
    pub fn camera_from_base(&self, j0: &SMatrix<f64, 6, N>, pose: &ArmPose) -> SMatrix<f64, 6, N> {
        let rct = pose.camera.rotation.matrix().transpose();
        let r = pose.camera.translation.vector - pose.tool.translation.vector;
        let top = -rct * r.cross_matrix();
        let mut out = SMatrix::<f64, 6, N>::zeros();
        for i in 0..N {
            let v = j0.fixed_view::<3, 1>(0, i);
            let w = j0.fixed_view::<3, 1>(3, i);
            let lin = rct * v + top * w;
            let ang = rct * w;
            out.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            out.fixed_view_mut::<3, 1>(3, i).copy_from(&ang);
        }
        out
    }
}

/// Joint position and speed limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits<const N: usize> {
    lower: [f64; N],
    upper: [f64; N],
    max_speed: [f64; N],
}

impl<const N: usize> JointLimits<N> {
    /// Limits with `lower < upper` (finite) and a positive finite speed per joint.
    pub fn new(
        lower: [f64; N],
        upper: [f64; N],
        max_speed: [f64; N],
    ) -> Result<Self, KinematicsError> {
        for joint in 0..N {
            let (lo, hi, sp) = (lower[joint], upper[joint], max_speed[joint]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi && sp.is_finite() && sp > 0.0) {
                return Err(KinematicsError::BadLimits {
                    joint,
                    lower: lo,
                    upper: hi,
                    speed: sp,
                });
            }
        }
        Ok(Self {
            lower,
            upper,
            max_speed,
        })
    }

    /// Lower position limits (rad).
    pub fn lower(&self) -> &[f64; N] {
        &self.lower
    }

    /// Upper position limits (rad).
    pub fn upper(&self) -> &[f64; N] {
        &self.upper
    }

    /// Speed limits (rad/s).
    pub fn max_speed(&self) -> &[f64; N] {
        &self.max_speed
    }

    /// True when every joint is finite and within `[lower, upper]`.
    pub fn contains(&self, q: &[f64; N]) -> bool {
        self.check(q).is_ok()
    }

    /// The first joint that is not finite or is outside its limits.
    pub fn check(&self, q: &[f64; N]) -> Result<(), KinematicsError> {
        for (joint, &value) in q.iter().enumerate() {
            if !value.is_finite() {
                return Err(KinematicsError::NonFiniteJoint { joint, value });
            }
            let (lower, upper) = (self.lower[joint], self.upper[joint]);
            if value < lower || value > upper {
                return Err(KinematicsError::OutOfLimits {
                    joint,
                    value,
                    lower,
                    upper,
                });
            }
        }
        Ok(())
    }

    /// `q` clamped into the limits.
    pub fn clamp(&self, q: &[f64; N]) -> [f64; N] {
        std::array::from_fn(|i| q[i].clamp(self.lower[i], self.upper[i]))
    }
}

impl JointLimits<OMX_JOINTS> {
    /// ROBOTIS URDF limits: j1 ±π, j2 [−1.5, 1.5], j3 [−1.5, 1.4],
    /// j4 [−1.7, 1.97] rad; 4.8 rad/s each.
    pub fn open_manipulator_x() -> Self {
        let pi = std::f64::consts::PI;
        Self {
            lower: [-pi, -1.5, -1.5, -1.7],
            upper: [pi, 1.5, 1.4, 1.97],
            max_speed: [4.8; 4],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_descriptions() {
        let omx = Chain::open_manipulator_x();
        let mut rows = *omx.rows();
        assert!(matches!(
            Chain::new(rows, [1.0, 0.5, -1.0, -1.0]),
            Err(KinematicsError::BadSign { joint: 1, .. })
        ));
        rows[2].d = f64::NAN;
        assert!(matches!(
            Chain::new(rows, *omx.signs()),
            Err(KinematicsError::NonFiniteDh {
                row: 2,
                name: "d",
                ..
            })
        ));
        assert!(matches!(
            Chain::<4>::from_slices(&omx.rows()[..3], omx.signs()),
            Err(KinematicsError::Length { got: 3, .. })
        ));
        assert!(CameraMount::new(Matrix3::identity() * 2.0, Vector3::zeros()).is_err());
        assert!(JointLimits::new([0.0], [0.0], [1.0]).is_err());
        let lim = JointLimits::open_manipulator_x();
        assert!(matches!(
            lim.check(&[0.0, 0.0, 1.5, 0.0]),
            Err(KinematicsError::OutOfLimits { joint: 2, .. })
        ));
        assert!(lim.contains(&[0.0; 4]));
    }
}
