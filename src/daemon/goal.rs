//! The goal the daemon starts with: the desired corners s* and their
//! depths Z*, from `ibvs.desired` (joints projected through the camera, or
//! corners in config pixels).
//!
//! Which tea bag the joints are projected onto: in simulation the `[sim]`
//! world's, on the real robot `[target]`'s. The real robot never takes the
//! simulator's bag: without `[target]` a goal given as joints is refused.

use super::DaemonError;
use crate::config::{CameraSource, Config, DesiredFeatures, DetectorKind, TargetConfig};
use crate::detect::truth::{self, TruthTarget};
use crate::ibvs::{Goal, Intrinsics};
use crate::kinematics::Arm;
use crate::servo::JointVec;

/// The tea bag the goal is seen on: `[sim]`'s in a simulated world, else
/// `[target]`'s, if the config has one. The world is simulated with the sim
/// servos (`sim`), and whenever the camera or the detector sees `[sim]`'s
/// scene (the sim camera, the truth detector with an external mock).
pub(super) fn goal_target(cfg: &Config, sim: bool) -> Option<TruthTarget> {
    let sim_world =
        sim || cfg.camera.source == CameraSource::Sim || cfg.detector.kind == DetectorKind::Truth;
    if sim_world {
        Some(super::perception::sim_target(cfg))
    } else {
        cfg.target.as_ref().map(truth_target)
    }
}

fn truth_target(t: &TargetConfig) -> TruthTarget {
    TruthTarget {
        centre: t.centre,
        size: t.size,
        yaw: t.yaw,
    }
}

/// s* and Z* from the config, at the detector's resolution. `target` is
/// [`goal_target`]'s bag. `q_now` is the pose the arm starts from (for the
/// depth of a goal given in pixels).
pub(super) fn initial_goal(
    cfg: &Config,
    arm: &Arm<4>,
    k: &Intrinsics,
    target: Option<&TruthTarget>,
    q_now: &JointVec,
) -> Result<Goal, DaemonError> {
    match &cfg.ibvs.desired {
        DesiredFeatures::Joints(q_star) => {
            let target = target.ok_or(DaemonError::NoTarget { joints: *q_star })?;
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
            // Without a known bag, 0.3 m: the paper's working distance.
            let z_star = target
                .and_then(|t| truth::observe(arm, k, t, q_now))
                .map_or([0.3; 4], |(_, z)| z);
            Ok(Goal { s_star, z_star })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parts(cfg: &Config) -> (Arm<4>, Intrinsics) {
        (cfg.arm().unwrap(), cfg.detector_intrinsics().unwrap())
    }

    #[test]
    fn the_real_robot_never_takes_the_sim_bag() {
        let mut cfg = Config::default();
        cfg.camera.source = CameraSource::V4l2;
        cfg.detector.kind = DetectorKind::Onnx;
        cfg.sim.tea_bag_centre = [0.25, 0.01, 0.0];
        assert!(cfg.target.is_none());
        // Simulated world: [sim]'s bag. Real robot: none without [target].
        assert_eq!(goal_target(&cfg, true).unwrap().centre, [0.25, 0.01, 0.0]);
        assert!(goal_target(&cfg, false).is_none());
        // The sim camera or the truth detector see [sim]'s world.
        let mut seen = cfg.clone();
        seen.camera.source = CameraSource::Sim;
        assert!(goal_target(&seen, false).is_some());
        seen.camera.source = CameraSource::Replay;
        seen.detector.kind = DetectorKind::Truth;
        assert!(goal_target(&seen, false).is_some());
        let (arm, k) = parts(&cfg);
        let q = [0.0; 4];
        let e = initial_goal(&cfg, &arm, &k, None, &q).unwrap_err();
        assert!(matches!(e, DaemonError::NoTarget { .. }), "{e}");
        assert!(e.to_string().contains("[target]"), "{e}");
        // With [target], its bag, not [sim]'s.
        cfg.target = Some(TargetConfig {
            size: [0.065, 0.05],
            centre: [0.27, 0.0, 0.0],
            yaw: 0.0,
        });
        let t = goal_target(&cfg, false).unwrap();
        assert_eq!(t.centre, [0.27, 0.0, 0.0]);
        let real = initial_goal(&cfg, &arm, &k, Some(&t), &q).unwrap();
        let sim = initial_goal(&cfg, &arm, &k, goal_target(&cfg, true).as_ref(), &q).unwrap();
        assert_ne!(real.s_star, sim.s_star);
    }

    #[test]
    fn a_goal_in_pixels_needs_no_target() {
        let mut cfg = Config::default();
        cfg.ibvs.desired = DesiredFeatures::Corners([
            [500.0, 300.0],
            [780.0, 300.0],
            [780.0, 500.0],
            [500.0, 500.0],
        ]);
        let (arm, k) = parts(&cfg);
        let g = initial_goal(&cfg, &arm, &k, None, &[0.0; 4]).unwrap();
        assert_eq!(g.z_star, [0.3; 4]);
    }
}
