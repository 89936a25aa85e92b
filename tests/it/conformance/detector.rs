//! `KeypointDetector` conformance: on a frame of the embedded sim scene at
//! the paper's goal pose, the target is found with its four corners in the
//! contract order (each within the detector's stated tolerance of the
//! renderer's ground truth, which is in that order) and scores in [0, 1];
//! a detector that reads pixels finds nothing in a blank frame and none in
//! a 0×0 one (an error or "not found", never a panic or a guess).

use std::sync::Arc;

use ibvs_sim::servos::ArmState;
use ibvsd::camera::{Camera, Frame};
use ibvsd::clock::StepClock;
use ibvsd::config::{Config, DesiredFeatures, SimTarget};
use ibvsd::daemon::{sim_camera_on, sim_target};
use ibvsd::detect::KeypointDetector;
use ibvsd::detect::apriltag::{AprilTagConfig, AprilTagDetector};
use ibvsd::detect::onnx::OnnxDetector;
use ibvsd::detect::quad::{QuadConfig, QuadDetector, QuadMethod};
use ibvsd::detect::truth::TruthDetector;
use ibvsd::keypoints::Pixel;

/// The arm held still at one pose.
struct Still([f64; 4]);

impl ArmState for Still {
    fn joint_angles(&self) -> Vec<f64> {
        self.0.to_vec()
    }
}

fn goal_joints(cfg: &Config) -> [f64; 4] {
    match cfg.ibvs.desired {
        DesiredFeatures::Joints(q) => q,
        DesiredFeatures::Corners(_) => panic!("the embedded sim config gives its goal as joints"),
    }
}

/// The embedded sim scene (or its four-tag variant) rendered at the goal
/// pose, and its true corners in the contract order.
fn scene_frame(target: SimTarget) -> (Config, Frame, [Pixel; 4]) {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.sim.target = target;
    let state = Arc::new(Still(goal_joints(&cfg)));
    let mut cam =
        sim_camera_on(&cfg, state, cfg.arm().unwrap(), Arc::new(StepClock::new())).unwrap();
    let mut frame = Frame::default();
    cam.grab(&mut frame).unwrap();
    let truth = cam.last_truth().expect("rendered").truth.corners;
    (cfg, frame, truth)
}

fn suite(det: &mut dyn KeypointDetector, target: SimTarget, tol_px: f64, reads_pixels: bool) {
    assert!(!det.name().is_empty());
    let (_, frame, truth) = scene_frame(target);
    let d = det
        .detect(&frame)
        .unwrap_or_else(|e| panic!("{}: {e}", det.name()))
        .unwrap_or_else(|| panic!("{}: target not found at the goal pose", det.name()));
    for (i, (c, t)) in d.corners.iter().zip(&truth).enumerate() {
        let err = ((c[0] - t[0]).powi(2) + (c[1] - t[1]).powi(2)).sqrt();
        assert!(
            err < tol_px,
            "{}: corner {} off by {err:.2} px",
            det.name(),
            i + 1
        );
    }
    assert!(
        d.scores.iter().all(|s| (0.0..=1.0).contains(s)),
        "{:?}",
        d.scores
    );
    if reads_pixels {
        let mut blank = Frame::new(frame.width, frame.height);
        blank.rgb.fill(128);
        let r = det.detect(&blank);
        assert!(
            matches!(r, Ok(None)),
            "{}: blank frame gave {r:?}",
            det.name()
        );
        let r = det.detect(&Frame::default());
        assert!(
            !matches!(r, Ok(Some(_))),
            "{}: 0x0 frame gave {r:?}",
            det.name()
        );
    }
}

#[test]
fn onnx_detector_with_the_shipped_model_conforms() {
    let mut cfg = crate::common::onnx::config("kp_valid");
    cfg.model = crate::common::onnx::root().join("models/keypoints-rt.onnx");
    let mut det = OnnxDetector::load(&cfg).unwrap();
    suite(&mut det, SimTarget::TeaBag, 1.0, true);
}

#[test]
fn quad_detectors_conform() {
    // The robust method's own bar is 1 px (detect::testset). The paper's
    // extreme-lines labeller intersects lines through the bag's extreme
    // points, which the rounded corners pull inwards: 1.85 px off here at
    // 320×180, so its tolerance is 3 px (the issue measured it far worse on
    // independent frames; this is a contract check, not its accuracy bar).
    for (method, tol_px) in [(QuadMethod::Robust, 1.0), (QuadMethod::ExtremeLines, 3.0)] {
        let mut det = QuadDetector::new(QuadConfig::with_method(method)).unwrap();
        suite(&mut det, SimTarget::TeaBag, tol_px, true);
    }
}

#[test]
fn apriltag_detector_conforms() {
    let mut det = AprilTagDetector::new(AprilTagConfig::default()).unwrap();
    suite(&mut det, SimTarget::Apriltags, 1.0, true);
}

#[test]
fn truth_detector_conforms() {
    let cfg = Config::embedded_sim().unwrap();
    let mut det = TruthDetector::new(
        Arc::new(Still(goal_joints(&cfg))),
        cfg.arm().unwrap(),
        cfg.detector_intrinsics().unwrap(),
        sim_target(&cfg),
    );
    suite(&mut det, SimTarget::TeaBag, 1e-6, false);
}
