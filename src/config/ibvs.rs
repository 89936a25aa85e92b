//! `[ibvs]`: the visual servoing law, its gain, interaction-matrix and depth
//! policies, and the goal.
//!
//! All pixel quantities here (desired corners, convergence threshold) are at
//! the intrinsics' calibration resolution (`camera.intrinsics.width ×
//! height`), whatever size the detector works at: one reference frame for
//! every pixel number in the file.

use serde::{Deserialize, Serialize};

use super::check::{Check, Exact, arr, ensure, exactly, non_negative, positive};
use crate::keypoints::{N_CORNERS, Pixel};
use crate::servo::{JointVec, N_JOINTS};

/// Which control law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Law {
    /// Task-space IBVS in joint space: q̇ = λ (L·J)⁺ e.
    Task,
    /// The paper's two-step law: V = λ L⁺ e, then q̇ = J⁺ V.
    Paper,
}

/// Which interaction matrix the law inverts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interaction {
    /// L(s, Z) at the current features.
    Current,
    /// L(s*, Z*) at the desired features (constant).
    Desired,
    /// ½ (L(s, Z) + L(s*, Z*)).
    Mean,
}

/// How the depth Z of each corner is estimated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Depth {
    /// The same depth for every corner: `{ constant = { z = 0.3 } }`.
    Constant {
        /// Depth in metres along the camera's optical axis (> 0).
        z: f64,
    },
    /// The desired pose's depths Z* for every corner (from
    /// `ibvs.desired.joints` by forward kinematics onto the target plane
    /// z = 0), as ViSP does with `vpServo::DESIRED`. Needs desired joints.
    Desired,
    /// Intersect each corner's viewing ray with a known plane n·p = offset
    /// (base frame) at the current pose: true depths for a flat target on
    /// the table. `{ plane = { normal = [0, 0, 1], offset = 0 } }`.
    Plane {
        /// Unit normal in the base frame.
        #[serde(deserialize_with = "arr")]
        normal: [f64; 3],
        /// Signed distance of the plane from the base origin along
        /// `normal`, metres.
        offset: f64,
    },
}

/// Adaptive gain λ(x) = (λ0 − λ∞)·exp(−λ'0·x / (λ0 − λ∞)) + λ∞ of the
/// error norm x (pixels), as ViSP's `vpAdaptiveGain`: large far away is
/// slow, small near the goal avoids overshoot. All three keys are required.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveGain {
    /// Gain at zero error, 1/s (> lambda_inf).
    pub lambda_0: f64,
    /// Gain for a very large error, 1/s (> 0).
    pub lambda_inf: f64,
    /// Slope of λ at zero error, 1/(s·px) (> 0).
    pub slope_0: f64,
}

/// The control gain: a number (`gain = 1.0`) or an adaptive table
/// (`gain = { lambda_0 = 4, lambda_inf = 0.4, slope_0 = 30 }`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gain {
    /// Constant λ, 1/s.
    Constant(f64),
    /// Error-dependent λ.
    Adaptive(AdaptiveGain),
}

impl Gain {
    /// λ for an error norm of `error_px` pixels.
    pub fn value(&self, error_px: f64) -> f64 {
        match *self {
            Gain::Constant(l) => l,
            Gain::Adaptive(AdaptiveGain {
                lambda_0,
                lambda_inf,
                slope_0,
            }) => {
                let span = lambda_0 - lambda_inf;
                span * (-slope_0 * error_px / span).exp() + lambda_inf
            }
        }
    }
}

impl Serialize for Gain {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Gain::Constant(l) => s.serialize_f64(*l),
            Gain::Adaptive(a) => a.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Gain {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct GainVisitor;
        impl<'de> serde::de::Visitor<'de> for GainVisitor {
            type Value = Gain;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(
                    "a number (constant gain λ, 1/s) or a table \
                     { lambda_0, lambda_inf, slope_0 } (adaptive gain)",
                )
            }
            fn visit_f64<E>(self, v: f64) -> Result<Gain, E> {
                Ok(Gain::Constant(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Gain, E> {
                Ok(Gain::Constant(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Gain, E> {
                Ok(Gain::Constant(v as f64))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<Gain, A::Error> {
                AdaptiveGain::deserialize(serde::de::value::MapAccessDeserializer::new(map))
                    .map(Gain::Adaptive)
            }
        }
        d.deserialize_any(GainVisitor)
    }
}

/// The goal: either desired corner pixels or desired joint angles (the
/// corners seen there). Exactly one in the file: `[ibvs.desired]` with
/// `corners = [[u, v], ×4]` or `joints = [q1, q2, q3, q4]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawDesired", into = "RawDesired")]
pub enum DesiredFeatures {
    /// s* directly: TL, TR, BR, BL in pixels at the intrinsics resolution.
    Corners([Pixel; N_CORNERS]),
    /// q* in rad (ROBOTIS convention): s* is what the camera sees there.
    Joints(JointVec),
}

/// The file form of [`DesiredFeatures`]: both keys optional so that "both"
/// and "neither" get a clear message.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDesired {
    #[serde(
        default,
        deserialize_with = "four_corners",
        skip_serializing_if = "Option::is_none"
    )]
    corners: Option<[Pixel; N_CORNERS]>,
    #[serde(
        default,
        deserialize_with = "joints",
        skip_serializing_if = "Option::is_none"
    )]
    joints: Option<JointVec>,
}

fn four_corners<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<[Pixel; N_CORNERS]>, D::Error> {
    let c: [Exact<f64, 2>; N_CORNERS] = exactly(d, "corners [u, v] (TL, TR, BR, BL)")?;
    Ok(Some(c.map(|p| p.0)))
}

fn joints<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<JointVec>, D::Error> {
    exactly(d, "joint angles (one per joint, the arm has 4)").map(Some)
}

impl TryFrom<RawDesired> for DesiredFeatures {
    type Error = String;
    fn try_from(raw: RawDesired) -> Result<Self, String> {
        match (raw.corners, raw.joints) {
            (Some(c), None) => Ok(DesiredFeatures::Corners(c)),
            (None, Some(q)) => Ok(DesiredFeatures::Joints(q)),
            (Some(_), Some(_)) => Err("give exactly one of `corners` or `joints`, not both".into()),
            (None, None) => Err(
                "give exactly one of `corners` (4 × [u, v] pixels) or `joints` (4 angles, rad)"
                    .into(),
            ),
        }
    }
}

impl From<DesiredFeatures> for RawDesired {
    fn from(d: DesiredFeatures) -> Self {
        match d {
            DesiredFeatures::Corners(c) => RawDesired {
                corners: Some(c),
                joints: None,
            },
            DesiredFeatures::Joints(q) => RawDesired {
                corners: None,
                joints: Some(q),
            },
        }
    }
}

/// `[ibvs]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IbvsConfig {
    /// "task" (default) or "paper".
    pub law: Law,
    /// λ: a number, 1/s (default 1.0, the paper's value), or an adaptive
    /// table { lambda_0, lambda_inf, slope_0 }.
    pub gain: Gain,
    /// "current" (default), "desired" or "mean".
    pub interaction: Interaction,
    /// Depth policy. Default: the table plane z = 0 in the base frame
    /// (true depths for the tea bag on the table).
    pub depth: Depth,
    /// Condition number above which the pseudo-inverses damp their
    /// smallest singular values (near a singularity the plain inverse would
    /// command huge joint rates). Below it the inverse is the plain
    /// Moore–Penrose one the reference vectors use. Default 1e4; ≥ 1.
    pub pinv_max_condition: f64,
    /// The goal. Default joints q* = (0, 0, −0.4, 1.6) rad (the paper's).
    pub desired: DesiredFeatures,
    /// Converged when ‖e‖, low-pass filtered with a time constant of a
    /// fifth of the dwell, stays below this many pixels (at the intrinsics
    /// resolution); servoing again above twice this. Default 4 px (1 px at
    /// the network's 320×180). Keep it above the detector's noise.
    pub convergence_px: f64,
    /// ... for this many seconds. Default 0.5 s.
    pub convergence_dwell_s: f64,
    /// Between frames, predict the features with ṡ = L·V from the commanded
    /// twist (vision is slower than the loop). Default true.
    pub propagate_features: bool,
    /// Features older than this many seconds are not used: the arm holds
    /// (zero velocity) until fresh ones arrive. Default 0.5 s.
    pub feature_timeout_s: f64,
}

impl Default for IbvsConfig {
    fn default() -> Self {
        IbvsConfig {
            law: Law::Task,
            gain: Gain::Constant(1.0),
            interaction: Interaction::Current,
            depth: Depth::Plane {
                normal: [0.0, 0.0, 1.0],
                offset: 0.0,
            },
            pinv_max_condition: 1e4,
            desired: DesiredFeatures::Joints([0.0, 0.0, -0.4, 1.6]),
            convergence_px: 4.0,
            convergence_dwell_s: 0.5,
            propagate_features: true,
            feature_timeout_s: 0.5,
        }
    }
}

impl IbvsConfig {
    /// `image` is the intrinsics' resolution, `limits` the joint limits,
    /// `period_s` the control period.
    pub(crate) fn validate(
        &self,
        image: [u32; 2],
        limits: &[[f64; 2]; N_JOINTS],
        period_s: f64,
    ) -> Check {
        match self.gain {
            Gain::Constant(l) => positive("ibvs.gain", l, "(1/s)")?,
            Gain::Adaptive(a) => {
                positive("ibvs.gain.lambda_inf", a.lambda_inf, "(1/s)")?;
                ensure(a.lambda_0 > a.lambda_inf, "ibvs.gain.lambda_0", || {
                    format!(
                        "must be > lambda_inf ({}), got {}",
                        a.lambda_inf, a.lambda_0
                    )
                })?;
                positive("ibvs.gain.slope_0", a.slope_0, "(1/(s·px))")?;
            }
        }
        match &self.depth {
            Depth::Constant { z } => positive("ibvs.depth.constant.z", *z, "m")?,
            Depth::Desired => ensure(
                matches!(self.desired, DesiredFeatures::Joints(_)),
                "ibvs.depth",
                || {
                    "\"desired\" depths come from the desired joints; with desired corners \
                     use a constant or plane depth"
                        .into()
                },
            )?,
            Depth::Plane { normal, .. } => {
                let n = normal.iter().map(|x| x * x).sum::<f64>().sqrt();
                ensure((n - 1.0).abs() <= 1e-6, "ibvs.depth.plane.normal", || {
                    format!("must be a unit vector, has length {n}")
                })?;
            }
        }
        ensure(
            self.pinv_max_condition.is_finite() && self.pinv_max_condition >= 1.0,
            "ibvs.pinv_max_condition",
            || {
                format!(
                    "must be a finite number ≥ 1, is {}",
                    self.pinv_max_condition
                )
            },
        )?;
        match &self.desired {
            DesiredFeatures::Corners(c) => check_corners(c, image)?,
            DesiredFeatures::Joints(q) => {
                check_within_limits("ibvs.desired.joints", q, limits)?;
            }
        }
        positive("ibvs.convergence_px", self.convergence_px, "px")?;
        non_negative("ibvs.convergence_dwell_s", self.convergence_dwell_s, "s")?;
        ensure(
            self.feature_timeout_s >= period_s,
            "ibvs.feature_timeout_s",
            || {
                format!(
                    "must be at least one control period ({period_s} s), got {}",
                    self.feature_timeout_s
                )
            },
        )
    }
}

/// Desired corners: inside the image, in contract order, not degenerate.
fn check_corners(c: &[Pixel; N_CORNERS], [w, h]: [u32; 2]) -> Check {
    for (i, p) in c.iter().enumerate() {
        ensure(
            (0.0..=f64::from(w)).contains(&p[0]) && (0.0..=f64::from(h)).contains(&p[1]),
            &format!("ibvs.desired.corners[{i}]"),
            || {
                format!(
                    "({}, {}) is outside the {w}×{h} image (pixels at the intrinsics resolution)",
                    p[0], p[1]
                )
            },
        )?;
    }
    match crate::keypoints::goal_quad_problem(c, w) {
        None => Ok(()),
        Some(why) => Err(super::Invalid::new("ibvs.desired.corners", why)),
    }
}

/// Each joint of `q` within its limit.
pub(crate) fn check_within_limits(
    path: &str,
    q: &JointVec,
    limits: &[[f64; 2]; N_JOINTS],
) -> Check {
    for (i, (&qi, &[lo, hi])) in q.iter().zip(limits).enumerate() {
        ensure(lo <= qi && qi <= hi, &format!("{path}[{i}]"), || {
            format!(
                "{qi} rad is outside joint {} limits [{lo}, {hi}] (robot.joint_limits[{i}])",
                i + 1
            )
        })?;
    }
    Ok(())
}
