//! The goal the daemon starts with: the desired corners s* and their
//! depths Z*, from `ibvs.desired` (joints projected through the camera, or
//! corners in config pixels).

use super::DaemonError;
use crate::config::{Config, DesiredFeatures};
use crate::detect::truth::{self, TruthTarget};
use crate::ibvs::{Goal, Intrinsics};
use crate::kinematics::Arm;
use crate::servo::JointVec;

/// s* and Z* from the config, at the detector's resolution. `q_now` is the
/// pose the arm starts from (for the depth of a goal given in pixels).
pub(super) fn initial_goal(
    cfg: &Config,
    arm: &Arm<4>,
    k: &Intrinsics,
    target: &TruthTarget,
    q_now: &JointVec,
) -> Result<Goal, DaemonError> {
    match &cfg.ibvs.desired {
        DesiredFeatures::Joints(q_star) => {
            let (c, z) = truth::observe(arm, k, target, q_star)
                .ok_or(DaemonError::TargetNotInView { joints: *q_star })?;
            Ok(Goal {
                s_star: std::array::from_fn(|i| c[i / 2][i % 2]),
                z_star: z,
            })
        }
        DesiredFeatures::Corners(c) => {
            let [sx, sy] = cfg.pixel_scale();
            let s_star =
                std::array::from_fn(|i| c[i / 2][i % 2] * if i % 2 == 0 { sx } else { sy });
            // Z* only matters for the desired/mean interaction matrix:
            // take the target plane's depth seen from the start pose.
            let z_star = truth::observe(arm, k, target, q_now).map_or([0.3; 4], |(_, z)| z);
            Ok(Goal { s_star, z_star })
        }
    }
}
