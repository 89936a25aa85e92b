//! The per-cycle IBVS controller the control loop calls.
//!
//! One [`Controller::step`] does FK, both Jacobians, depths, the
//! interaction matrix, the gain, the law, joint-limit holding and speed
//! saturation, with fixed-size types only (no heap allocation).

use nalgebra::{SMatrix, SVector};

use super::interaction::{interaction_normalized4, interaction_px4};
use super::law::{LawSolution, paper_joints, paper_twist, task_law};
use super::pinv::Damping;
use super::{IbvsError, Intrinsics, Plane, check_depth};
use crate::kinematics::{Arm, JointLimits, OMX_JOINTS};

/// Which control law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Law {
    /// `q̇ = λ (L·J)⁺ e` (default).
    #[default]
    Task,
    /// The paper's `V = λ L⁺ e`, then `q̇ = J⁺ V`.
    Paper,
}

/// Which interaction matrix (as ViSP's `vpServo` CURRENT / DESIRED / MEAN).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InteractionVariant {
    /// `L(s, Z)` (default).
    #[default]
    Current,
    /// `L(s*, Z*)`, constant over the servo.
    Desired,
    /// `½ (L(s, Z) + L(s*, Z*))`.
    Mean,
}

/// The units the error and the interaction matrix are expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FeatureSpace {
    /// Pixels (default): `L = diag(fx, fy)·Lx`, `e` in px.
    #[default]
    Pixel,
    /// Normalized coordinates, as ViSP's `vpServo` (differs slightly from
    /// the pixel form when fx ≠ fy, because the pseudo-inverse weighs rows).
    Normalized,
}

/// How the current depths Z are obtained (desired depths Z* come with the [`Goal`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DepthPolicy {
    /// Every point at this depth (m), current and desired alike.
    Constant(f64),
    /// Use the goal's desired depths Z* as current depths.
    Desired,
    /// Intersect each point's viewing ray from the current camera pose with
    /// a known target plane (base frame).
    Plane(Plane),
    /// Depths are supplied to each step (sim truth, stereo).
    Measured,
}

/// Feedback gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gain {
    /// Constant λ.
    Constant(f64),
    /// ViSP's adaptive gain `λ(‖e‖) = (λ0 − λ∞)·exp(−λ'0‖e‖/(λ0 − λ∞)) + λ∞`:
    /// λ0 at zero error, λ∞ for large errors, λ'0 the slope at zero.
    Adaptive {
        lambda_0: f64,
        lambda_inf: f64,
        slope_0: f64,
    },
}

impl Gain {
    /// λ for an error norm (in the feature space's units).
    pub fn at(&self, err: f64) -> f64 {
        match *self {
            Gain::Constant(l) => l,
            Gain::Adaptive {
                lambda_0,
                lambda_inf,
                slope_0,
            } => {
                let d = lambda_0 - lambda_inf;
                d * (-slope_0 * err / d).exp() + lambda_inf
            }
        }
    }

    fn validate(&self) -> Result<(), IbvsError> {
        let ok = match *self {
            Gain::Constant(l) => l.is_finite() && l > 0.0,
            Gain::Adaptive {
                lambda_0,
                lambda_inf,
                slope_0,
            } => {
                lambda_inf.is_finite()
                    && lambda_0.is_finite()
                    && slope_0.is_finite()
                    && lambda_inf > 0.0
                    && lambda_0 > lambda_inf
                    && slope_0 > 0.0
            }
        };
        if ok {
            Ok(())
        } else {
            Err(IbvsError::Config {
                key: "gain",
                reason: "need λ > 0, or λ0 > λ∞ > 0 and λ'0 > 0",
            })
        }
    }
}

/// Controller settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    pub law: Law,
    pub variant: InteractionVariant,
    pub features: FeatureSpace,
    pub depth: DepthPolicy,
    pub gain: Gain,
    pub damping: Damping,
    /// A joint whose next position (q + q̇·dt) would come within this many
    /// rad of a limit, moving outward, is held (rad, ≥ 0).
    pub limit_margin: f64,
    /// Optional extra speed cap (rad/s) below the joint limits' speeds.
    pub max_joint_speed: Option<f64>,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            law: Law::Task,
            variant: InteractionVariant::Current,
            features: FeatureSpace::Pixel,
            depth: DepthPolicy::Measured,
            gain: Gain::Constant(1.0),
            damping: Damping::default(),
            limit_margin: 0.01,
            max_joint_speed: None,
        }
    }
}

/// Desired features and their depths (taught at the goal pose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    /// s* = (u1*, v1*, …, u4*, v4*) in pixels.
    pub s_star: [f64; 8],
    /// Z* of each point at the goal pose (m).
    pub z_star: [f64; 4],
}

/// What one control step decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput {
    /// Joint velocity command (rad/s), after holding and saturation.
    pub qdot: [f64; 4],
    /// Camera twist (v; ω) in camera axes the command produces, `J·q̇`.
    pub camera_twist: [f64; 6],
    /// e = s* − s (px).
    pub error: [f64; 8],
    /// ‖e‖ (px).
    pub error_norm: f64,
    /// Gain used this step.
    pub lambda: f64,
    /// Condition number (see [`LawSolution::info`]); ∞ when rank-deficient.
    pub cond: f64,
    /// Some singular value was damped.
    pub damped: bool,
    /// Joints held at (or about to reach) a limit.
    pub held: [bool; 4],
    /// The velocity vector was scaled down to the speed limit.
    pub saturated: bool,
    /// Current depths used (m).
    pub depths: [f64; 4],
}

/// The IBVS controller for the 4-joint arm.
#[derive(Debug, Clone)]
pub struct Controller {
    arm: Arm<OMX_JOINTS>,
    intrinsics: Intrinsics,
    limits: JointLimits<OMX_JOINTS>,
    config: ControllerConfig,
}

fn finite_all(what: &'static str, v: &[f64]) -> Result<(), IbvsError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(IbvsError::NonFinite {
            what,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}

impl Controller {
    /// Build a controller; rejects invalid gains, margins, speed caps and depths.
    pub fn new(
        arm: Arm<OMX_JOINTS>,
        intrinsics: Intrinsics,
        limits: JointLimits<OMX_JOINTS>,
        config: ControllerConfig,
    ) -> Result<Self, IbvsError> {
        config.gain.validate()?;
        if !(config.limit_margin.is_finite() && config.limit_margin >= 0.0) {
            return Err(IbvsError::Config {
                key: "limit_margin",
                reason: "must be finite and ≥ 0",
            });
        }
        if let Some(v) = config.max_joint_speed
            && !(v.is_finite() && v > 0.0)
        {
            return Err(IbvsError::Config {
                key: "max_joint_speed",
                reason: "must be finite and > 0",
            });
        }
        if !(config.damping.max_condition.is_finite() && config.damping.max_condition > 1.0) {
            return Err(IbvsError::Config {
                key: "damping.max_condition",
                reason: "must be finite and > 1",
            });
        }
        if let DepthPolicy::Constant(z) = config.depth {
            check_depth(0, z)?;
        }
        Ok(Self {
            arm,
            intrinsics,
            limits,
            config,
        })
    }

    /// Settings.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Intrinsics the features are measured with.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The arm model.
    pub fn arm(&self) -> &Arm<OMX_JOINTS> {
        &self.arm
    }

    /// Joint limits.
    pub fn limits(&self) -> &JointLimits<OMX_JOINTS> {
        &self.limits
    }

    /// One control cycle: joint velocities that drive the features `s`
    /// (pixels, the controller's intrinsics' resolution) toward the goal.
    /// `z_measured` is required with [`DepthPolicy::Measured`] and ignored
    /// otherwise; `dt` is the control period used to predict limit hits.
    pub fn step(
        &mut self,
        q: &[f64; 4],
        s: &[f64; 8],
        goal: &Goal,
        z_measured: Option<&[f64; 4]>,
        dt: f64,
    ) -> Result<StepOutput, IbvsError> {
        finite_all("q", q)?;
        finite_all("s", s)?;
        finite_all("s_star", &goal.s_star)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(IbvsError::Config {
                key: "dt",
                reason: "must be finite and > 0",
            });
        }
        let cfg = self.config;
        let k = self.intrinsics;
        let (j0, pose) = self.arm.jacobians(q);
        let jc = self.arm.camera_from_base(&j0, &pose);

        let z_star = match cfg.depth {
            DepthPolicy::Constant(z) => [z; 4],
            _ => goal.z_star,
        };
        let z: [f64; 4] = match cfg.depth {
            DepthPolicy::Constant(z) => [z; 4],
            DepthPolicy::Desired => goal.z_star,
            DepthPolicy::Measured => *z_measured.ok_or(IbvsError::MissingDepths)?,
            DepthPolicy::Plane(plane) => {
                let mut z = [0.0; 4];
                for (i, zi) in z.iter_mut().enumerate() {
                    let x = k.pixel_to_normalized([s[2 * i], s[2 * i + 1]]);
                    *zi = plane
                        .depth_along(&pose.camera, x)
                        .ok_or(IbvsError::RayMissesPlane { point: i })?;
                }
                z
            }
        };
        for i in 0..4 {
            check_depth(i, z[i])?;
            check_depth(i, z_star[i])?;
        }

        let e_px = SVector::<f64, 8>::from_fn(|i, _| goal.s_star[i] - s[i]);
        let error_norm = e_px.norm();
        let (l, e) = match cfg.features {
            FeatureSpace::Pixel => {
                let l = || interaction_px4(&k, s, &z);
                let ls = || interaction_px4(&k, &goal.s_star, &z_star);
                (self.select(l, ls), e_px)
            }
            FeatureSpace::Normalized => {
                let xn = normalize(&k, s);
                let xs = normalize(&k, &goal.s_star);
                let l = || interaction_normalized4(&xn, &z);
                let ls = || interaction_normalized4(&xs, &z_star);
                let e = SVector::<f64, 8>::from_fn(|i, _| xs[i] - xn[i]);
                (self.select(l, ls), e)
            }
        };
        let lambda = cfg.gain.at(e.norm());

        let (qdot, info, held) = self.solve_with_limits(q, &l, &jc, &e, lambda, dt)?;

        // Speed saturation: scale the whole vector so direction is kept.
        let mut scale = 1.0f64;
        for i in 0..4 {
            let mut vmax = self.limits.max_speed()[i];
            if let Some(cap) = cfg.max_joint_speed {
                vmax = vmax.min(cap);
            }
            let a = qdot[i].abs();
            if a > vmax {
                scale = scale.min(vmax / a);
            }
        }
        let qdot = qdot * scale;
        let twist = jc * qdot;
        Ok(StepOutput {
            qdot: [qdot[0], qdot[1], qdot[2], qdot[3]],
            camera_twist: std::array::from_fn(|i| twist[i]),
            error: std::array::from_fn(|i| e_px[i]),
            error_norm,
            lambda,
            cond: info.cond,
            damped: info.damped,
            held,
            saturated: scale < 1.0,
            depths: z,
        })
    }

    fn select(
        &self,
        current: impl Fn() -> SMatrix<f64, 8, 6>,
        desired: impl Fn() -> SMatrix<f64, 8, 6>,
    ) -> SMatrix<f64, 8, 6> {
        match self.config.variant {
            InteractionVariant::Current => current(),
            InteractionVariant::Desired => desired(),
            InteractionVariant::Mean => (current() + desired()) * 0.5,
        }
    }

    /// Solve the law; any free joint whose command would carry it to
    /// within the margin of a limit (moving outward) is held and the law
    /// re-solved without it, until no new joint needs holding.
    fn solve_with_limits(
        &self,
        q: &[f64; 4],
        l: &SMatrix<f64, 8, 6>,
        jc: &SMatrix<f64, 6, 4>,
        e: &SVector<f64, 8>,
        lambda: f64,
        dt: f64,
    ) -> Result<(SVector<f64, 4>, super::PinvInfo, [bool; 4]), IbvsError> {
        let cfg = &self.config;
        let mut held = [false; 4];
        let paper_v = match cfg.law {
            Law::Paper => Some(paper_twist(l, e, lambda, &cfg.damping)?),
            Law::Task => None,
        };
        loop {
            let sol: LawSolution = match paper_v {
                None => task_law(l, jc, e, lambda, &held, &cfg.damping)?,
                Some((v, li)) => {
                    let (qdot, ji) = paper_joints(jc, &v, &held, &cfg.damping)?;
                    LawSolution {
                        qdot,
                        twist: v,
                        info: super::PinvInfo {
                            cond: li.cond.max(ji.cond),
                            damped: li.damped || ji.damped,
                        },
                    }
                }
            };
            let mut changed = false;
            for i in 0..4 {
                if held[i] {
                    continue;
                }
                let v = sol.qdot[i];
                let next = q[i] + v * dt;
                let hi = self.limits.upper()[i] - cfg.limit_margin;
                let lo = self.limits.lower()[i] + cfg.limit_margin;
                if (v > 0.0 && next > hi) || (v < 0.0 && next < lo) {
                    held[i] = true;
                    changed = true;
                }
            }
            if !changed {
                return Ok((sol.qdot, sol.info, held));
            }
            if held.iter().all(|&h| h) {
                return Ok((
                    SVector::zeros(),
                    super::PinvInfo {
                        cond: f64::INFINITY,
                        damped: false,
                    },
                    held,
                ));
            }
        }
    }
}

fn normalize(k: &Intrinsics, s: &[f64; 8]) -> [f64; 8] {
    let mut x = [0.0; 8];
    for i in 0..4 {
        let n = k.pixel_to_normalized([s[2 * i], s[2 * i + 1]]);
        x[2 * i] = n[0];
        x[2 * i + 1] = n[1];
    }
    x
}
