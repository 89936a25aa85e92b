//! `[sim]`: the simulated world (used when camera.source or servo.backend
//! is "sim").

use serde::{Deserialize, Serialize};

use super::check::{Check, arr, ensure, in_range, per_joint, positive};
use crate::servo::{JointVec, N_JOINTS};

/// What the simulated camera looks at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SimTarget {
    /// The paper's tea bag; its corners are the features.
    TeaBag,
    /// Four tag36h11 tags (ids 0–3) at the corners of a square centred at
    /// `tea_bag_centre`, turned by `tea_bag_yaw`; the tag centres are the
    /// features (for `detector.kind = "apriltag"`).
    Apriltags,
}

/// `[sim]`. Defaults are the paper's experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Tea bag length (along base x at yaw 0) and width, metres. Default
    /// (0.065, 0.05).
    #[serde(deserialize_with = "arr")]
    pub tea_bag_size: [f64; 2],
    /// Centre of the tea bag in the base frame, metres; z = 0 is the table.
    /// Default (0.27, 0, 0).
    #[serde(deserialize_with = "arr")]
    pub tea_bag_centre: [f64; 3],
    /// Rotation of the tea bag about the table normal, rad. Default 0.
    pub tea_bag_yaw: f64,
    /// Joint angles at start, rad (ROBOTIS convention). Default q* + (0.10,
    /// 0.05, −0.05, −0.10) = (0.10, 0.05, −0.45, 1.50).
    #[serde(deserialize_with = "per_joint")]
    pub q0: JointVec,
    /// "tea-bag" (default) or "apriltags" (the four-tag scene).
    pub target: SimTarget,
    /// With target = "apriltags": distance between neighbouring tag
    /// centres, m. Default 0.055: the four centres span a square about the
    /// tea bag's size, so the paper's poses see it whole.
    pub tag_spacing: f64,
    /// With target = "apriltags": tag size across the black border, m
    /// (must leave a gap: < tag_spacing). Default 0.025 (≈ 3 px per cell
    /// at 320×180 from the paper's goal pose).
    pub tag_size: f64,
    /// In lockstep, render (and detect) one frame every this many control
    /// cycles; 1 (default) gives fresh features every cycle, as in the
    /// paper's simulation.
    pub render_every: u32,
    /// Seed of every random choice in the sim (noise, faults). Default 0.
    pub seed: u64,
    /// iceoryx2 service on which a mock chain running as its own process
    /// (`ibvs-sim servos --arm-service NAME`) publishes the arm's true
    /// joint state. Used when `detector.kind = "truth"` without `--sim`
    /// (`servo.backend = "serial"` on the mock's `--link` path): the truth
    /// detector must see where the arm really is, not what the bus says.
    /// Default `"ibvs-sim/arm"` (the mock's default).
    pub arm_service: String,
    /// A fault plan (`ibvs_sim::fault::FaultPlan`, TOML or JSON) for the
    /// in-process mock chain of `ibvsd run --sim`: each entry's `at_s` is
    /// seconds after the daemon started (the soak test's random faults).
    /// Absent (default): no faults.
    pub fault_plan: Option<std::path::PathBuf>,
    /// A renderer-v4 look for the tea bag scene
    /// (`ibvs_sim::render::look`): the appearance families it is drawn
    /// from — "train", or a held-out one: "held-out-paper" (kraft),
    /// "held-out-table" (check cloth), "held-out-font" (serif print),
    /// "held-out-all". The bag keeps `tea_bag_size`, `tea_bag_centre` and
    /// `tea_bag_yaw`; its paper, print, 3-D shape, the table, the
    /// look-alike distractors and the light change. Absent (default): the
    /// paper's scene.
    pub look: Option<ibvs_sim::render::Split>,
    /// Seed of the look's draw (with `look`). Default 0.
    pub look_seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            tea_bag_size: [0.065, 0.05],
            tea_bag_centre: [0.27, 0.0, 0.0],
            tea_bag_yaw: 0.0,
            q0: [0.10, 0.05, -0.45, 1.50],
            target: SimTarget::TeaBag,
            tag_spacing: 0.055,
            tag_size: 0.025,
            render_every: 1,
            seed: 0,
            arm_service: ibvs_sim::arm_service::DEFAULT_SERVICE.to_owned(),
            fault_plan: None,
            look: None,
            look_seed: 0,
        }
    }
}

impl SimConfig {
    pub(crate) fn validate(&self, limits: &[[f64; 2]; N_JOINTS]) -> Check {
        positive("sim.tea_bag_size[0]", self.tea_bag_size[0], "m")?;
        positive("sim.tea_bag_size[1]", self.tea_bag_size[1], "m")?;
        for (i, &c) in self.tea_bag_centre.iter().enumerate() {
            in_range(&format!("sim.tea_bag_centre[{i}]"), c, -2.0, 2.0)?;
        }
        positive("sim.tag_spacing", self.tag_spacing, "m")?;
        positive("sim.tag_size", self.tag_size, "m")?;
        // A tag is 10 cells across its white border, 8 across the black one.
        ensure(
            self.tag_size * 1.25 < self.tag_spacing,
            "sim.tag_size",
            || {
                format!(
                    "tags of {} m (with their white border {} m) would touch at sim.tag_spacing = {} m",
                    self.tag_size,
                    self.tag_size * 1.25,
                    self.tag_spacing
                )
            },
        )?;
        super::ibvs::check_within_limits("sim.q0", &self.q0, limits)?;
        in_range("sim.render_every", self.render_every, 1, 100_000)?;
        in_range("sim.seed", self.seed, 0, i64::MAX as u64)?;
        in_range("sim.look_seed", self.look_seed, 0, i64::MAX as u64)?;
        if self.arm_service.is_empty() {
            return Err(super::error::Invalid::new(
                "sim.arm_service",
                "must not be empty (an iceoryx2 service name)".to_owned(),
            ));
        }
        Ok(())
    }
}
