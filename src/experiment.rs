//! The paper's servoing experiment as a pure kinematic simulation.
//!
//! No rendering, no servos: the arm follows the commanded joint velocities
//! exactly (`q ← q + q̇·dt`), features are the exact projections of the tea
//! bag's corners (ordered by [`crate::keypoints::order_corners`]) and the
//! depths are the true ones. This isolates the control law: the error
//! should fall from ≈ 88 px roughly as `e^(−λt)` (DESIGN.md, Sim).

use nalgebra::Vector3;
use thiserror::Error;

use crate::ibvs::{
    Controller, ControllerConfig, DepthPolicy, Gain, Goal, IbvsError, InteractionVariant,
    Intrinsics, Law,
};
use crate::keypoints::{Pixel, order_corners};
use crate::kinematics::{Arm, JointLimits, KinematicsError, OMX_JOINTS, Pose};

/// Why the experiment could not run.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ExperimentError {
    /// A corner of the target is not in front of the camera at this iteration.
    #[error("iteration {iteration}: target corner {corner} is behind the camera")]
    NotVisible { iteration: usize, corner: usize },
    /// The controller rejected a step.
    #[error("iteration {iteration}: {source}")]
    Control {
        iteration: usize,
        #[source]
        source: IbvsError,
    },
    /// The start pose is outside the joint limits.
    #[error("{which}: {source}")]
    Pose {
        which: &'static str,
        #[source]
        source: KinematicsError,
    },
    /// A setting is invalid.
    #[error("experiment setting `{0}` is invalid")]
    Setting(&'static str),
    /// The controller could not be built.
    #[error("controller: {0}")]
    Controller(#[source] IbvsError),
}

/// A flat rectangular target (the tea bag) on a horizontal plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Centre in the base frame (m).
    pub centre: [f64; 3],
    /// Side along base x (m).
    pub length_x: f64,
    /// Side along base y (m).
    pub width_y: f64,
}

impl Default for Target {
    /// DESIGN.md: 0.065 × 0.05 m centred (0.27, 0, 0), long side along base x.
    fn default() -> Self {
        Self {
            centre: [0.27, 0.0, 0.0],
            length_x: 0.065,
            width_y: 0.05,
        }
    }
}

impl Target {
    /// The four corners in the base frame (unordered).
    pub fn corners(&self) -> [Vector3<f64>; 4] {
        let [cx, cy, cz] = self.centre;
        let (hx, hy) = (self.length_x / 2.0, self.width_y / 2.0);
        [
            Vector3::new(cx - hx, cy - hy, cz),
            Vector3::new(cx + hx, cy - hy, cz),
            Vector3::new(cx + hx, cy + hy, cz),
            Vector3::new(cx - hx, cy + hy, cz),
        ]
    }
}

/// Settings of the experiment; `Default` is the paper's run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExperimentConfig {
    pub arm: Arm<OMX_JOINTS>,
    pub limits: JointLimits<OMX_JOINTS>,
    pub intrinsics: Intrinsics,
    pub target: Target,
    /// Goal joint vector: desired corners are those seen here. It may lie
    /// outside the limits (an unreachable goal; the arm then stops at the
    /// best pose the limits allow).
    pub q_star: [f64; 4],
    /// Start joint vector.
    pub q0: [f64; 4],
    pub lambda: f64,
    pub dt: f64,
    pub iterations: usize,
    pub law: Law,
    pub variant: InteractionVariant,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        let q_star = [0.0, 0.0, -0.4, 1.6];
        let d = [0.10, 0.05, -0.05, -0.10];
        Self {
            arm: Arm::open_manipulator_x(),
            limits: JointLimits::open_manipulator_x(),
            intrinsics: Intrinsics::zed_mini_320x180(),
            target: Target::default(),
            q_star,
            q0: std::array::from_fn(|i| q_star[i] + d[i]),
            lambda: 1.0,
            dt: 0.005,
            iterations: 1500,
            law: Law::Task,
            variant: InteractionVariant::Current,
        }
    }
}

/// What the controller sees at the start of the experiment: the goal
/// (corners and depths at `q_star`) and the features at `q0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartView {
    /// s* and Z* seen at `q_star`.
    pub goal: Goal,
    /// The start joints `q0`.
    pub q: [f64; 4],
    /// Corners seen at `q0`, px.
    pub s: [f64; 8],
    /// Their depths, m.
    pub z: [f64; 4],
}

impl ExperimentConfig {
    /// The first step's inputs (benchmarks and allocation tests time and
    /// count exactly this step); `Err(corner)` when a corner is not in view.
    pub fn start_view(&self) -> Result<StartView, usize> {
        let see = |q: &[f64; 4]| observe(&self.intrinsics, &self.arm.camera_pose(q), &self.target);
        let (s_star, z_star) = see(&self.q_star)?;
        let (s, z) = see(&self.q0)?;
        Ok(StartView {
            goal: Goal { s_star, z_star },
            q: self.q0,
            s,
            z,
        })
    }
}

/// What the run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentResult {
    /// ‖e‖ (px) before each iteration; `error_norms[k]` is at t = k·dt,
    /// and the last entry is after the final iteration (length iterations + 1).
    pub error_norms: Vec<f64>,
    /// Joint vector after the last iteration.
    pub q_final: [f64; 4],
    /// Desired features (px).
    pub s_star: [f64; 8],
    /// Features at the start (px).
    pub s_initial: [f64; 8],
    /// Iterations in which some joint was held at a limit.
    pub held_steps: usize,
    /// Iterations in which the speed was saturated.
    pub saturated_steps: usize,
}

impl ExperimentResult {
    /// ‖e‖ at time `t` (s) of a run with period `dt` (nearest sample).
    pub fn error_at(&self, t: f64, dt: f64) -> Option<f64> {
        let k = (t / dt).round();
        (k >= 0.0)
            .then(|| self.error_norms.get(k as usize).copied())
            .flatten()
    }
}

/// Exact ordered corners and their depths seen from `camera`.
pub fn observe(
    k: &Intrinsics,
    camera: &Pose,
    target: &Target,
) -> Result<([f64; 8], [f64; 4]), usize> {
    let mut px = [[0.0; 2]; 4];
    let mut z = [0.0; 4];
    for (i, c) in target.corners().iter().enumerate() {
        let (p, zi) = k.project(camera, c).ok_or(i)?;
        px[i] = p;
        z[i] = zi;
    }
    let ordered: [Pixel; 4] = order_corners(px);
    let mut s = [0.0; 8];
    let mut zs = [0.0; 4];
    for (j, o) in ordered.iter().enumerate() {
        // order_corners permutes copies, so exact equality finds the source.
        let src = px.iter().position(|p| p == o).unwrap_or(j);
        s[2 * j] = o[0];
        s[2 * j + 1] = o[1];
        zs[j] = z[src];
    }
    Ok((s, zs))
}

/// Run the experiment.
pub fn run(cfg: &ExperimentConfig) -> Result<ExperimentResult, ExperimentError> {
    if !(cfg.dt.is_finite() && cfg.dt > 0.0) {
        return Err(ExperimentError::Setting("dt"));
    }
    cfg.limits
        .check(&cfg.q0)
        .map_err(|source| ExperimentError::Pose {
            which: "q0",
            source,
        })?;
    let mut ctl = Controller::new(
        cfg.arm,
        cfg.intrinsics,
        cfg.limits,
        ControllerConfig {
            law: cfg.law,
            variant: cfg.variant,
            depth: DepthPolicy::Measured,
            gain: Gain::Constant(cfg.lambda),
            ..ControllerConfig::default()
        },
    )
    .map_err(ExperimentError::Controller)?;
    let see = |q: &[f64; 4], iteration: usize| {
        observe(&cfg.intrinsics, &cfg.arm.camera_pose(q), &cfg.target)
            .map_err(|corner| ExperimentError::NotVisible { iteration, corner })
    };
    let (s_star, z_star) = see(&cfg.q_star, 0)?;
    let goal = Goal { s_star, z_star };
    let mut q = cfg.q0;
    let mut error_norms = Vec::with_capacity(cfg.iterations + 1);
    let (s_initial, _) = see(&q, 0)?;
    let (mut held_steps, mut saturated_steps) = (0, 0);
    for iteration in 0..cfg.iterations {
        let (s, z) = see(&q, iteration)?;
        let out = ctl
            .step(&q, &s, &goal, Some(&z), cfg.dt)
            .map_err(|source| ExperimentError::Control { iteration, source })?;
        error_norms.push(out.error_norm);
        held_steps += usize::from(out.held.iter().any(|&h| h));
        saturated_steps += usize::from(out.saturated);
        for (qi, vi) in q.iter_mut().zip(out.qdot) {
            *qi += vi * cfg.dt;
        }
    }
    let (s, _) = see(&q, cfg.iterations)?;
    error_norms.push(
        s.iter()
            .zip(&s_star)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt(),
    );
    Ok(ExperimentResult {
        error_norms,
        q_final: q,
        s_star,
        s_initial,
        held_steps,
        saturated_steps,
    })
}
