//! The true feature error of a sim run: the exact projection of the target
//! at the mock arm's *true* joint angles against s*.
//!
//! The loop's own ‖e‖ is computed from what the detector reported (and
//! propagated): with a real detector it includes the detector's error, so
//! it cannot tell how close the arm really got. This measures that, on
//! demand (it reads the mock's joints, which allocates, so it is not done
//! on the control thread's cycle path).

use std::sync::Arc;

use ibvs_sim::servos::ArmState;

use crate::detect::truth::{self, TruthTarget};
use crate::ibvs::Intrinsics;
use crate::kinematics::{Arm, OMX_JOINTS};

/// Measures the true feature error (px at the detector's resolution).
pub struct TrueError {
    arm_state: Arc<dyn ArmState>,
    arm: Arm<OMX_JOINTS>,
    k: Intrinsics,
    target: TruthTarget,
}

impl std::fmt::Debug for TrueError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrueError")
            .field("target", &self.target)
            .finish_non_exhaustive()
    }
}

impl TrueError {
    /// For the mock arm `arm_state` seen through `arm` and `k`.
    pub fn new(
        arm_state: Arc<dyn ArmState>,
        arm: Arm<OMX_JOINTS>,
        k: Intrinsics,
        target: TruthTarget,
    ) -> Self {
        Self {
            arm_state,
            arm,
            k,
            target,
        }
    }

    /// The true corners now (TL, TR, BR, BL), or `None` when the target is
    /// not wholly in view.
    pub fn corners(&self) -> Option<[[f64; 2]; 4]> {
        let a = self.arm_state.joint_angles();
        let q: [f64; OMX_JOINTS] = a.get(..OMX_JOINTS)?.try_into().ok()?;
        truth::observe(&self.arm, &self.k, &self.target, &q).map(|(c, _)| c)
    }

    /// ‖s_true − s*‖ (px), or `None` when the target is not wholly in view.
    pub fn error_px(&self, s_star: &[f64; 8]) -> Option<f64> {
        let c = self.corners()?;
        let sq: f64 = (0..8).map(|i| (c[i / 2][i % 2] - s_star[i]).powi(2)).sum();
        Some(sq.sqrt())
    }
}
