//! The `truth` detector (simulation only): the exact projected corners of
//! the tea bag as the camera sees it from the mock arm's *true* joint state.
//!
//! It ignores the frame's pixels and reads the simulated world instead
//! ([`ibvs_sim::servos::ArmState`] → forward kinematics → pinhole
//! projection → [`order_corners`]), so the control loop can be tested apart
//! from perception: any error left is the controller's, the servo bus's or
//! the timing's. A [`TruthFaults`] handle makes it go blind on demand (the
//! sim's feature-loss fault).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use ibvs_sim::servos::ArmState;
use nalgebra::Vector3;

use super::{DetectError, Detection, KeypointDetector};
use crate::camera::Frame;
use crate::ibvs::Intrinsics;
use crate::keypoints::{N_CORNERS, Pixel, order_corners};
use crate::kinematics::{Arm, OMX_JOINTS};

/// The target as the truth detector sees it: a flat rectangle on the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthTarget {
    /// Centre in the base frame, m.
    pub centre: [f64; 3],
    /// Side lengths (along the rectangle's own x, y), m.
    pub size: [f64; 2],
    /// Rotation about the table normal (base z), rad.
    pub yaw: f64,
}

impl TruthTarget {
    /// The four corners in the base frame (unordered).
    pub fn corners(&self) -> [Vector3<f64>; N_CORNERS] {
        let [cx, cy, cz] = self.centre;
        let (hx, hy) = (self.size[0] / 2.0, self.size[1] / 2.0);
        let (s, c) = self.yaw.sin_cos();
        [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
            .map(|(x, y)| Vector3::new(cx + c * x - s * y, cy + s * x + c * y, cz))
    }
}

/// Ordered corners (TL, TR, BR, BL, px) of `target` seen from the camera
/// at joint angles `q`, with each corner's depth Z (m); `None` when a corner
/// is behind the camera or outside the image.
pub fn observe(
    arm: &Arm<OMX_JOINTS>,
    k: &Intrinsics,
    target: &TruthTarget,
    q: &[f64; OMX_JOINTS],
) -> Option<([Pixel; N_CORNERS], [f64; N_CORNERS])> {
    let camera = arm.camera_pose(q);
    let mut px = [[0.0; 2]; N_CORNERS];
    let mut z = [0.0; N_CORNERS];
    for ((p, zi), c) in px.iter_mut().zip(z.iter_mut()).zip(target.corners()) {
        let (pix, depth) = k.project(&camera, &c)?;
        let inside = (0.0..=f64::from(k.width)).contains(&pix[0])
            && (0.0..=f64::from(k.height)).contains(&pix[1]);
        if !inside {
            return None;
        }
        *p = pix;
        *zi = depth;
    }
    let ordered = order_corners(px);
    // order_corners permutes copies, so exact equality finds the source.
    let zs = ordered.map(|o| px.iter().position(|p| *p == o).map_or(f64::NAN, |i| z[i]));
    Some((ordered, zs))
}

/// Fault hook of a [`TruthDetector`]: cheap to clone, usable from any thread.
#[derive(Debug, Clone, Default)]
pub struct TruthFaults {
    blind: Arc<AtomicBool>,
}

impl TruthFaults {
    /// While blind, every detection is "target not in view" (`Ok(None)`).
    pub fn set_blind(&self, blind: bool) {
        self.blind.store(blind, Ordering::Release);
    }

    /// Whether the detector is blind now.
    pub fn is_blind(&self) -> bool {
        self.blind.load(Ordering::Acquire)
    }
}

/// Exact corners from the simulated arm's true pose.
pub struct TruthDetector {
    arm_state: Arc<dyn ArmState>,
    arm: Arm<OMX_JOINTS>,
    intrinsics: Intrinsics,
    target: TruthTarget,
    faults: TruthFaults,
}

impl std::fmt::Debug for TruthDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TruthDetector")
            .field("target", &self.target)
            .field("blind", &self.faults.is_blind())
            .finish_non_exhaustive()
    }
}

impl TruthDetector {
    /// `intrinsics` are at the resolution the detector reports in (the
    /// frames' size: the corners are scaled to the frame given to `detect`
    /// if it differs).
    pub fn new(
        arm_state: Arc<dyn ArmState>,
        arm: Arm<OMX_JOINTS>,
        intrinsics: Intrinsics,
        target: TruthTarget,
    ) -> Self {
        Self {
            arm_state,
            arm,
            intrinsics,
            target,
            faults: TruthFaults::default(),
        }
    }

    /// The fault hook.
    pub fn faults(&self) -> TruthFaults {
        self.faults.clone()
    }

    /// Ordered corners (px at the intrinsics' resolution) seen at joint
    /// angles `q`, or `None` when a corner is behind the camera or outside
    /// the image.
    pub fn corners_at(&self, q: &[f64; OMX_JOINTS]) -> Option<[Pixel; N_CORNERS]> {
        observe(&self.arm, &self.intrinsics, &self.target, q).map(|(c, _)| c)
    }
}

impl KeypointDetector for TruthDetector {
    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, DetectError> {
        if self.faults.is_blind() {
            return Ok(None);
        }
        let angles = self.arm_state.joint_angles();
        if angles.len() < OMX_JOINTS {
            return Err(DetectError::Input {
                detector: "truth".into(),
                reason: format!(
                    "the simulated arm reports {} joints, need {OMX_JOINTS}",
                    angles.len()
                ),
            });
        }
        let q: [f64; OMX_JOINTS] = std::array::from_fn(|i| angles[i]);
        let Some(mut corners) = self.corners_at(&q) else {
            return Ok(None);
        };
        // Report in the frame's pixels when a real frame is given.
        if frame.width > 0 && frame.height > 0 {
            let sx = f64::from(frame.width) / f64::from(self.intrinsics.width);
            let sy = f64::from(frame.height) / f64::from(self.intrinsics.height);
            for c in &mut corners {
                c[0] *= sx;
                c[1] *= sy;
            }
        }
        Ok(Some(Detection {
            corners,
            scores: [1.0; N_CORNERS],
        }))
    }

    fn name(&self) -> &str {
        "truth"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::{Target, observe};

    struct Fixed([f64; 4]);
    impl ArmState for Fixed {
        fn joint_angles(&self) -> Vec<f64> {
            self.0.to_vec()
        }
    }

    fn detector(q: [f64; 4]) -> TruthDetector {
        TruthDetector::new(
            Arc::new(Fixed(q)),
            Arm::open_manipulator_x(),
            Intrinsics::zed_mini_320x180(),
            TruthTarget {
                centre: [0.27, 0.0, 0.0],
                size: [0.065, 0.05],
                yaw: 0.0,
            },
        )
    }

    #[test]
    fn matches_the_experiments_observation_and_goes_blind() {
        let q = [0.1, 0.05, -0.45, 1.5];
        let mut d = detector(q);
        let arm = Arm::open_manipulator_x();
        let (s, _) = observe(
            &Intrinsics::zed_mini_320x180(),
            &arm.camera_pose(&q),
            &Target::default(),
        )
        .unwrap();
        let det = d.detect(&Frame::default()).unwrap().expect("in view");
        for i in 0..4 {
            assert!((det.corners[i][0] - s[2 * i]).abs() < 1e-9);
            assert!((det.corners[i][1] - s[2 * i + 1]).abs() < 1e-9);
        }
        d.faults().set_blind(true);
        assert_eq!(d.detect(&Frame::default()).unwrap(), None);
        d.faults().set_blind(false);
        // A 640x360 frame gets corners scaled by 2.
        let big = d.detect(&Frame::new(640, 360)).unwrap().unwrap();
        assert!((big.corners[2][0] - 2.0 * det.corners[2][0]).abs() < 1e-9);
    }

    #[test]
    fn looking_away_is_not_found() {
        // Base turned by 90°: the tea bag is out of view.
        let mut d = detector([1.57, 0.0, -0.4, 1.6]);
        assert_eq!(d.detect(&Frame::default()).unwrap(), None);
    }
}
