//! The vision parts of the daemon: the detector the config names, the
//! camera it needs (the sim renderer, a replay folder, the V4L2 device, or
//! a stamp-only source for the truth detector), the lens undistortion, the
//! fault-campaign wrappers, and the pipeline that joins them.
//!
//! The truth detector reads the mock arm's true joint state: in process
//! with `--sim`, else over iceoryx2 (`sim.arm_service`) from a mock
//! running as its own process (`ibvs-sim servos`).

use std::sync::Arc;
use std::time::Duration;

use ibvs_sim::servos::{ArmState, MockChain};

use super::{DaemonError, RunOptions, TrueError};
use crate::camera::sim::{SimCamera, SimCameraConfig};
use crate::camera::{Camera, CameraError, CameraOpener, StampCamera, faulty_opener};
use crate::clock::Clock;
use crate::config::{CameraSource, Config, DetectorKind, QuadMethod, SimTarget};
use crate::control::vision::{Reopen, VisionFlags, VisionPipeline};
use crate::detect::apriltag::{AprilTagConfig, AprilTagDetector};
use crate::detect::onnx::{OnnxConfig, OnnxDetector};
use crate::detect::quad::{QuadConfig, QuadDetector};
use crate::detect::truth::{TruthDetector, TruthFaults, TruthTarget};
use crate::detect::{FaultyDetector, KeypointDetector};
use crate::ibvs::Intrinsics;
use crate::keypoints::Keypoints;
use crate::kinematics::Arm;
use crate::mailbox::MailboxWriter;

/// Consecutive failed grabs after which the vision pipeline closes the
/// camera and reopens it with back-off: two timeouts (1 s at the default
/// `camera.timeout_ms`) is a stall, not a slow frame.
const CAMERA_REOPEN_AFTER_ERRORS: u32 = 2;

/// How long the build waits for the external mock's first arm sample (it
/// publishes about every millisecond once running).
const REMOTE_ARM_WAIT: Duration = Duration::from_secs(5);

/// The vision side, built.
pub(super) struct Perception {
    /// Camera → detector → mailbox (run by the vision thread, or by the
    /// loop itself in lockstep).
    pub pipeline: VisionPipeline,
    /// The truth detector's fault hook, when it is the detector.
    pub truth_faults: Option<TruthFaults>,
    /// Sim only: the true feature error probe.
    pub true_error: Option<TrueError>,
    /// The pipeline's fault flags and counters.
    pub flags: VisionFlags,
}

/// What the vision side is built from.
pub(super) struct VisionInputs<'a> {
    pub cfg: &'a Config,
    pub opts: &'a RunOptions,
    /// The in-process mock chain (sim).
    pub chain: Option<&'a MockChain>,
    pub arm: Arm<4>,
    /// Detector-resolution intrinsics.
    pub k: Intrinsics,
    pub clock: &'a Arc<dyn Clock>,
}

/// The sim scene's target as the truth detector sees it: the tea bag's
/// corners, or (`sim.target = "apriltags"`) the four tag centres, which
/// form a square of side `sim.tag_spacing` centred where the bag would be.
pub fn sim_target(cfg: &Config) -> TruthTarget {
    let size = match cfg.sim.target {
        SimTarget::TeaBag => cfg.sim.tea_bag_size,
        SimTarget::Apriltags => [cfg.sim.tag_spacing; 2],
    };
    TruthTarget {
        centre: cfg.sim.tea_bag_centre,
        size,
        yaw: cfg.sim.tea_bag_yaw,
    }
}

/// The sim camera: renders the config's scene from the true pose that
/// `state` reports (forward kinematics of the true joint angles + camera
/// mount).
pub fn sim_camera_on(
    cfg: &Config,
    state: Arc<dyn ArmState>,
    arm: Arm<4>,
    clock: Arc<dyn Clock>,
) -> Result<SimCamera, CameraError> {
    let intrinsics = cfg.detector_intrinsics().map_err(|e| CameraError::Open {
        source_name: "sim".into(),
        reason: e.to_string(),
    })?;
    // The paper's scene with `[sim]`'s target (tea bag or four tags).
    let mut scene = cfg.sim_scene(None);
    scene.seed = cfg.sim.seed;
    let config = SimCameraConfig {
        intrinsics,
        fps: f64::from(cfg.camera.frame_rate.max(1)),
        scene,
        // The configured lens (k1, k2, p1, p2, k3; a rational model's k4–k6
        // are not rendered), so a distortion in the config is seen.
        distortion: cfg.camera.intrinsics.camera_model().distortion,
        ..SimCameraConfig::default()
    };
    let pose = Box::new(move || {
        let a = state.joint_angles();
        let q: [f64; 4] = a.get(..4)?.try_into().ok()?;
        Some(crate::config::to_isometry(&arm.camera_pose(&q)))
    });
    SimCamera::new(config, pose, clock)
}

/// Build the vision side: detector and camera, undistortion, fault hooks,
/// the pipeline (with reopen on failure), and the sim's true-error probe.
pub(super) fn build(
    v: &VisionInputs<'_>,
    writer: MailboxWriter<Option<Keypoints>>,
) -> Result<Perception, DaemonError> {
    let cfg = v.cfg;
    let (detector, open_camera, truth_faults) = detector_and_camera(v)?;
    let detector = undistorting(cfg, detector);
    let true_error = v
        .chain
        .map(|c| TrueError::new(c.arm(), v.arm, v.k, sim_target(cfg)));
    // Fault campaign hooks: wrappers only when asked for.
    let timeout = Duration::from_millis(u64::from(cfg.camera.timeout_ms));
    let mut open_camera = match &v.opts.camera_faults {
        Some(h) => faulty_opener(
            open_camera,
            h.clone(),
            v.clock.clone(),
            timeout,
            cfg.sim.seed,
        ),
        None => open_camera,
    };
    let detector: Box<dyn KeypointDetector> = match &v.opts.detector_faults {
        Some(h) => Box::new(FaultyDetector::new(detector, h.clone())),
        None => detector,
    };
    let camera = open_camera()?;
    let mut pipeline = VisionPipeline::new(camera, detector, writer);
    pipeline.set_busy_work(v.opts.vision_load);
    pipeline.set_reopen(Reopen {
        open: open_camera,
        clock: v.clock.clone(),
        backoff: Duration::from_millis(u64::from(cfg.camera.reopen_backoff_ms)),
        backoff_max: Duration::from_millis(u64::from(cfg.camera.reopen_backoff_max_ms)),
        after_errors: CAMERA_REOPEN_AFTER_ERRORS,
    });
    let flags = pipeline.flags();
    Ok(Perception {
        pipeline,
        truth_faults,
        true_error,
        flags,
    })
}

type DetectorAndCamera = (Box<dyn KeypointDetector>, CameraOpener, Option<TruthFaults>);

/// The configured detector and the camera it needs.
fn detector_and_camera(v: &VisionInputs<'_>) -> Result<DetectorAndCamera, DaemonError> {
    let cfg = v.cfg;
    let detector: Box<dyn KeypointDetector> = match cfg.detector.kind {
        DetectorKind::Truth => return truth_detector_and_camera(v),
        DetectorKind::Onnx => {
            let c = OnnxConfig::from_detector_config(&cfg.detector)?;
            Box::new(OnnxDetector::load(&c)?)
        }
        DetectorKind::Quad => {
            let method = match cfg.detector.quad_method {
                QuadMethod::Robust => crate::detect::quad::QuadMethod::Robust,
                QuadMethod::ExtremeLines => crate::detect::quad::QuadMethod::ExtremeLines,
            };
            Box::new(QuadDetector::new(QuadConfig::with_method(method))?)
        }
        // Ids 0–3: the four tags of the sim's four-tag scene.
        DetectorKind::Apriltag => Box::new(AprilTagDetector::new(AprilTagConfig::default())?),
    };
    let open = image_camera_opener(cfg, v.chain, v.arm, v.clock)?;
    Ok((detector, open, None))
}

/// The truth detector on the mock's true joints, with stamp-only frames
/// (or, `--render`, real rendered frames that it ignores: a realistic
/// vision-thread load).
fn truth_detector_and_camera(v: &VisionInputs<'_>) -> Result<DetectorAndCamera, DaemonError> {
    let cfg = v.cfg;
    let arm_state = match v.chain {
        Some(chain) => chain.arm(),
        None => remote_arm(&cfg.sim.arm_service)?,
    };
    let d = TruthDetector::new(arm_state, v.arm, v.k, sim_target(cfg));
    let faults = d.faults();
    let cam: CameraOpener = match (v.opts.render, v.chain) {
        (true, Some(chain)) => {
            let mut sim_cfg = cfg.clone();
            sim_cfg.camera.source = CameraSource::Sim;
            image_camera_opener(&sim_cfg, Some(chain), v.arm, v.clock)?
        }
        _ => {
            let frame_period = (!v.opts.lockstep)
                .then(|| Duration::from_secs_f64(1.0 / f64::from(cfg.camera.frame_rate.max(1))));
            let (clock, size) = (v.clock.clone(), [v.k.width, v.k.height]);
            Box::new(move || {
                Ok(
                    Box::new(StampCamera::new(clock.clone(), size, frame_period))
                        as Box<dyn Camera>,
                )
            })
        }
    };
    Ok((Box::new(d), cam, Some(faults)))
}

/// Pixel detectors see the lens's distortion: undistort their corners
/// (the truth detector already gives exact pinhole projections).
fn undistorting(cfg: &Config, detector: Box<dyn KeypointDetector>) -> Box<dyn KeypointDetector> {
    match (
        cfg.detector.kind,
        crate::calib::lens_from_config(&cfg.camera.intrinsics),
    ) {
        (DetectorKind::Truth, _) | (_, None) => detector,
        (_, Some(lens)) => Box::new(crate::calib::UndistortingDetector::new(detector, lens)),
    }
}

/// Opens the camera for a detector that needs pixels: the sim camera in
/// sim, a replay folder for `camera.source = "replay"`, the V4L2 device.
/// Called once at start and again by the vision pipeline whenever a
/// failing camera is reopened; the first open happens here, so a camera
/// that cannot open is a start-up error.
fn image_camera_opener(
    cfg: &Config,
    chain: Option<&MockChain>,
    arm: Arm<4>,
    clock: &Arc<dyn Clock>,
) -> Result<CameraOpener, DaemonError> {
    match (cfg.camera.source, chain) {
        (CameraSource::Sim, Some(chain)) => {
            let (cfg, state, clock) = (cfg.clone(), chain.arm(), clock.clone());
            // Fail now, at start-up, on a config the renderer refuses.
            sim_camera_on(&cfg, state.clone(), arm, clock.clone())?;
            Ok(Box::new(move || {
                sim_camera_on(&cfg, state.clone(), arm, clock.clone())
                    .map(|c| Box::new(c) as Box<dyn Camera>)
            }))
        }
        (CameraSource::Replay, _) => {
            let dir = cfg
                .camera
                .replay_path
                .clone()
                .ok_or(DaemonError::ReplayPathMissing)?;
            let open = move || {
                crate::camera::replay::ReplayCamera::open(&dir, true)
                    .map(|c| Box::new(c) as Box<dyn Camera>)
            };
            open()?;
            Ok(Box::new(open))
        }
        (CameraSource::V4l2, _) => {
            use crate::camera::v4l2::{PixelFormat as V4l2Format, V4l2Camera, V4l2Config};
            let c = &cfg.camera;
            let v = V4l2Config {
                device: c.device.clone(),
                width: c.width,
                height: c.height,
                format: match c.pixel_format {
                    crate::config::PixelFormat::Yuyv => V4l2Format::Yuyv,
                    crate::config::PixelFormat::Mjpeg => V4l2Format::Mjpeg,
                },
                fps: c.frame_rate,
                left_half: c.crop == crate::config::Crop::LeftHalf,
                output_size: None,
                timeout: Duration::from_millis(u64::from(c.timeout_ms)),
                buffers: 4,
            };
            let open = move || V4l2Camera::open(&v).map(|c| Box::new(c) as Box<dyn Camera>);
            // CameraError::Open names the device path.
            open()?;
            Ok(Box::new(open))
        }
        (CameraSource::Sim, None) => Err(DaemonError::SimCameraNeedsSim),
    }
}

/// The true arm state of a mock chain running as its own process
/// (`ibvs-sim servos`), read from its iceoryx2 arm service. Waits for the
/// first sample so a missing mock is a clear start-up error, not a stream
/// of detector errors.
fn remote_arm(service: &str) -> Result<Arc<dyn ArmState>, DaemonError> {
    let remote = ibvs_sim::arm_service::RemoteArm::open(service)?;
    remote
        .wait_for(0, REMOTE_ARM_WAIT)
        .map_err(|source| DaemonError::NoExternalMock {
            service: service.to_owned(),
            source,
        })?;
    Ok(Arc::new(remote))
}
