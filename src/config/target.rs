//! `[target]`: where the tea bag lies on the real robot's table. The real
//! robot's goal from `ibvs.desired.joints` is the bag as the camera would
//! see it at those joints, so the daemon needs to know the bag; without
//! this section it used to take the simulator's `[sim]` bag silently.
//! Under `--sim` (or `servo.backend = "sim"`) the world is `[sim]`'s and
//! this section is not used.

use serde::{Deserialize, Serialize};

use super::check::{Check, arr, in_range, positive};

/// `[target]`: the tea bag on the table plane, in the arm's base frame.
/// Every key must be given: a default bag would silently be wrong.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetConfig {
    /// Length (along base x at yaw 0) and width of the bag, metres (the
    /// paper's: 0.065 × 0.05).
    #[serde(deserialize_with = "arr")]
    pub size: [f64; 2],
    /// Centre of the bag in the base frame, metres; z is the table's
    /// height (0 when the arm stands on the table).
    #[serde(deserialize_with = "arr")]
    pub centre: [f64; 3],
    /// Rotation of the bag about the table normal (base z), radians.
    pub yaw: f64,
}

impl TargetConfig {
    pub(crate) fn validate(&self) -> Check {
        for (i, &s) in self.size.iter().enumerate() {
            positive(&format!("target.size[{i}]"), s, "m")?;
            in_range(&format!("target.size[{i}]"), s, 0.0, 0.5)?;
        }
        for (i, &c) in self.centre.iter().enumerate() {
            in_range(&format!("target.centre[{i}]"), c, -1.0, 1.0)?;
        }
        in_range(
            "target.yaw",
            self.yaw,
            -std::f64::consts::TAU,
            std::f64::consts::TAU,
        )
    }
}
