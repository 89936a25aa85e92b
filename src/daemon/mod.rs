//! Wiring: from a [`Config`] to running parts (servo bus, vision, control
//! loop, sinks), simulation mode, and the run itself.
//!
//! `--sim` starts the mock servo chain in-process on a pseudo-terminal,
//! reading the daemon's own clock (stepped in `--lockstep`), and opens it
//! with the real [`DynamixelBus`]: the driver's bytes go over a real pty to
//! the mock. The truth detector reads the mock arm's true joint state: in
//! process with `--sim`, else over iceoryx2 (`sim.arm_service`) from a mock
//! running as its own process (`ibvs-sim servos`).

pub mod bench;
mod faults;
mod stamp_camera;
mod true_error;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use ibvs_sim::servos::{ChainConfig, MockChain, ServoSnapshot};

pub use faults::{DetectorFaults, FaultyCamera, FaultyDetector, faulty_opener};
pub use stamp_camera::StampCamera;
pub use true_error::TrueError;

use crate::camera::sim::{SimCamera, SimCameraConfig};
use crate::camera::{Camera, CameraError};
use crate::clock::{Clock, MonotonicClock, StepClock};
use crate::config::{
    Config, ConvertError, DesiredFeatures, DetectorKind, QuadMethod, ServoBackend, SimTarget,
};
use crate::control::LoopBus;
use crate::control::features::FeatureTracker;
use crate::control::stats::LoopStats;
use crate::control::vision::{
    self, CameraOpener, Reopen, VisionFlags, VisionPipeline, VisionThread,
};
use crate::control::{ControlLoop, LoopParts, LoopSettings, StopAfter, rt};
use crate::ctl::CtlServer;
use crate::detect::KeypointDetector;
use crate::detect::apriltag::{AprilTagConfig, AprilTagDetector};
use crate::detect::onnx::{OnnxConfig, OnnxDetector};
use crate::detect::quad::{QuadConfig, QuadDetector};
use crate::detect::truth::{self, TruthDetector, TruthFaults, TruthTarget};
use crate::ibvs::{Controller, Goal, IbvsError};
use crate::mailbox::mailbox;
use crate::servo::{BusError, DynamixelBus};
use crate::telemetry::csv::CsvWriter;
use crate::telemetry::{BackgroundPublisher, Publisher, StateSink};

/// Why the daemon could not be built or run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A config section did not convert.
    #[error(transparent)]
    Convert(#[from] ConvertError),
    /// The controller refused its settings.
    #[error("controller: {0}")]
    Controller(#[from] IbvsError),
    /// The servo bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The mock servo chain failed.
    #[error(transparent)]
    Sim(#[from] ibvs_sim::servos::SimError),
    /// A thread or file could not be created.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// The config asks for something this build or mode cannot do.
    #[error("{0}")]
    Unsupported(String),
    /// The operator socket could not be opened.
    #[error("operator socket: {0}")]
    Ctl(#[from] crate::ctl::CtlError),
    /// The external mock's arm state service failed.
    #[error(transparent)]
    ArmService(#[from] ibvs_sim::arm_service::ArmServiceError),
    /// The goal cannot be computed.
    #[error("goal: {0}")]
    Goal(String),
}

/// Command-line level choices of `ibvsd run`.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Run against the in-process mock servo chain (and sim camera).
    pub sim: bool,
    /// Stepped clock, one period per cycle, no sleeping.
    pub lockstep: bool,
    /// Start servoing at once (implied by `sim`).
    pub autostart: bool,
    /// Write every State as CSV here.
    pub record: Option<PathBuf>,
    /// Extra busy CPU per vision frame (benchmark load).
    pub vision_load: Duration,
    /// With the truth detector, still render every frame with the sim
    /// camera (realistic vision-thread load; the truth ignores the pixels).
    pub render: bool,
    /// Read the servos but write nothing to them (`--dry-run`): see
    /// [`crate::control::sink::DryRunBus`].
    pub dry_run: bool,
    /// Fault campaign: wrap the camera so this handle can make it stall,
    /// vanish, or deliver garbage or wrong-size frames.
    pub camera_faults: Option<ibvs_sim::camera_fault::CameraFaultHandle>,
    /// Fault campaign: wrap the detector so this handle can make it fail or
    /// swap it for another mid-run.
    pub detector_faults: Option<DetectorFaults>,
    /// Sim only: the bus transaction deadline against the mock instead of
    /// the built-in one (500 ms in lockstep, where wall time does not
    /// matter — except to a test that makes a servo silent on purpose and
    /// then waits out that deadline every cycle).
    pub sim_reply_deadline: Option<Duration>,
}

/// What a finished run measured.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Loop statistics.
    pub stats: LoopStats,
    /// Mock servo snapshots (joint ids in order) after the stop, sim only.
    pub final_servos: Vec<ServoSnapshot>,
    /// Vision frames processed.
    pub frames: u64,
    /// Sim only: the true feature error at the stop, px at the detector's
    /// resolution (exact projection at the mock's true joints vs s*);
    /// `None` outside sim or with the target out of view.
    pub final_true_error_px: Option<f64>,
}

/// The assembled daemon.
pub struct Daemon {
    /// The control loop (tests step it with `cycle()`).
    pub control: ControlLoop,
    clock: Arc<dyn Clock>,
    vision: Option<VisionPipeline>,
    chain: Option<MockChain>,
    joint_ids: [u8; 4],
    truth_faults: Option<TruthFaults>,
    ctl_server: Option<CtlServer>,
    loop_cfg: crate::config::LoopConfig,
    true_error: Option<TrueError>,
    vision_flags: VisionFlags,
}

impl std::fmt::Debug for Daemon {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Daemon")
            .field("control", &self.control)
            .field("sim", &self.chain.is_some())
            .finish_non_exhaustive()
    }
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

/// The sim camera: renders the config's scene from the mock arm's true
/// pose (forward kinematics of the true joint angles + camera mount).
pub fn sim_camera(
    cfg: &Config,
    chain: &MockChain,
    arm: crate::kinematics::Arm<4>,
    clock: Arc<dyn Clock>,
) -> Result<SimCamera, DaemonError> {
    sim_camera_on(cfg, chain.arm(), arm, clock)
}

/// [`sim_camera`] on any source of the true joint state.
pub fn sim_camera_on(
    cfg: &Config,
    state: Arc<dyn ibvs_sim::servos::ArmState>,
    arm: crate::kinematics::Arm<4>,
    clock: Arc<dyn Clock>,
) -> Result<SimCamera, DaemonError> {
    use ibvs_sim::render::Intrinsics as RenderK;
    let k = cfg.detector_intrinsics()?;
    // The paper's scene with `[sim]`'s target (tea bag or four tags).
    let mut scene = cfg.sim_scene(None);
    scene.seed = cfg.sim.seed;
    let config = SimCameraConfig {
        intrinsics: RenderK {
            fx: k.fx,
            fy: k.fy,
            u0: k.u0,
            v0: k.v0,
            width: k.width,
            height: k.height,
        },
        fps: f64::from(cfg.camera.frame_rate.max(1)),
        scene,
        // The configured lens (k1, k2, p1, p2, k3; a rational model's k4–k6
        // are not rendered), so a distortion in the config is seen.
        distortion: sim_distortion(cfg.camera.intrinsics.distortion.as_deref()),
        ..SimCameraConfig::default()
    };
    let pose = Box::new(move || {
        let a = state.joint_angles();
        let q: [f64; 4] = a.get(..4)?.try_into().ok()?;
        Some(crate::config::to_isometry(&arm.camera_pose(&q)))
    });
    SimCamera::new(config, pose, clock).map_err(|e| DaemonError::Unsupported(e.to_string()))
}

/// The renderer's distortion from the config's coefficients.
fn sim_distortion(d: Option<&[f64]>) -> ibvs_sim::render::Distortion {
    let c = |i: usize| d.and_then(|d| d.get(i)).copied().unwrap_or(0.0);
    ibvs_sim::render::Distortion {
        k1: c(0),
        k2: c(1),
        p1: c(2),
        p2: c(3),
        k3: c(4),
    }
}

/// Opens the camera for a detector that needs pixels: the sim camera in
/// sim, a replay folder for `camera.source = "replay"`, the V4L2 device.
/// Called once at start and again by the vision pipeline whenever a
/// failing camera is reopened.
fn image_camera_opener(
    cfg: &Config,
    chain: Option<&MockChain>,
    arm: crate::kinematics::Arm<4>,
    clock: &Arc<dyn Clock>,
) -> Result<CameraOpener, DaemonError> {
    use crate::config::CameraSource;
    let unsupported = |e: CameraError| DaemonError::Unsupported(e.to_string());
    match (cfg.camera.source, chain) {
        (CameraSource::Sim, Some(chain)) => {
            let (cfg, state, clock) = (cfg.clone(), chain.arm(), clock.clone());
            // Fail now, at start-up, on a config the renderer refuses.
            sim_camera_on(&cfg, state.clone(), arm, clock.clone())?;
            Ok(Box::new(move || {
                sim_camera_on(&cfg, state.clone(), arm, clock.clone())
                    .map(|c| Box::new(c) as Box<dyn Camera>)
                    .map_err(|e| CameraError::Open {
                        source_name: "sim".into(),
                        reason: e.to_string(),
                    })
            }))
        }
        (CameraSource::Replay, _) => {
            let dir = cfg.camera.replay_path.clone().ok_or_else(|| {
                DaemonError::Unsupported(
                    "camera.source = \"replay\" needs camera.replay_path".into(),
                )
            })?;
            let open = move || {
                crate::camera::replay::ReplayCamera::open(&dir, true)
                    .map(|c| Box::new(c) as Box<dyn Camera>)
            };
            open().map_err(unsupported)?;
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
            let device = c.device.clone();
            let open = move || V4l2Camera::open(&v).map(|c| Box::new(c) as Box<dyn Camera>);
            // CameraError::Open names the device path.
            open().map_err(|e| {
                DaemonError::Unsupported(format!("camera.device {}: {e}", device.display()))
            })?;
            Ok(Box::new(open))
        }
        (CameraSource::Sim, None) => Err(DaemonError::Unsupported(
            "camera.source = \"sim\" needs the simulator (--sim)".into(),
        )),
    }
}

/// Consecutive failed grabs after which the vision pipeline closes the
/// camera and reopens it with back-off: two timeouts (1 s at the default
/// `camera.timeout_ms`) is a stall, not a slow frame.
const CAMERA_REOPEN_AFTER_ERRORS: u32 = 2;

/// How long `build` waits for the external mock's first arm sample (it
/// publishes about every millisecond once running).
const REMOTE_ARM_WAIT: Duration = Duration::from_secs(5);

/// The true arm state of a mock chain running as its own process
/// (`ibvs-sim servos`), read from its iceoryx2 arm service. Waits for the
/// first sample so a missing mock is a clear start-up error, not a stream
/// of detector errors.
fn remote_arm(service: &str) -> Result<Arc<dyn ibvs_sim::servos::ArmState>, DaemonError> {
    let remote = ibvs_sim::arm_service::RemoteArm::open(service)?;
    remote.wait_for(0, REMOTE_ARM_WAIT).map_err(|e| {
        DaemonError::Unsupported(format!(
            "detector.kind = \"truth\" without --sim reads the true arm state of an \
             external mock (`ibvs-sim servos --arm-service {service}`, key sim.arm_service): {e}"
        ))
    })?;
    Ok(Arc::new(remote))
}

/// States queued for the telemetry thread (over a second at 200 Hz).
const TELEMETRY_QUEUE: usize = 256;

/// Transaction deadline used against the mock: the mock is a thread on a
/// possibly loaded machine, not a servo, so a late reply should cost an
/// overrun rather than a bus fault. Lockstep does not care about wall time.
const SIM_DEADLINE_LOCKSTEP_US: u32 = 500_000;
const SIM_DEADLINE_REALTIME_US: u32 = 20_000;
/// Goal records the in-process mock keeps in real time (5 s at 200 Hz).
const SIM_REALTIME_GOAL_LOG: usize = 4_000;

impl Daemon {
    /// Build every part from `cfg`; `extra_sink` also receives each State.
    pub fn build(
        cfg: &Config,
        opts: &RunOptions,
        extra_sink: Option<Box<dyn StateSink>>,
    ) -> Result<Daemon, DaemonError> {
        let sim = opts.sim || cfg.servo.backend == ServoBackend::Sim;
        if opts.lockstep && !sim {
            return Err(DaemonError::Unsupported(
                "--lockstep needs the simulated servo chain (--sim)".into(),
            ));
        }
        let step_clock = StepClock::new();
        let clock: Arc<dyn Clock> = if opts.lockstep {
            Arc::new(step_clock.clone())
        } else {
            Arc::new(MonotonicClock)
        };
        let arm = cfg.arm()?;
        let limits = cfg.joint_limits()?;
        let k = cfg.detector_intrinsics()?;
        let target = sim_target(cfg);

        // Servo bus (mock chain on a pty in sim).
        let mut dcfg = cfg.dynamixel_config();
        let chain = if sim {
            let mut ids = cfg.servo.ids.to_vec();
            ids.push(cfg.servo.gripper_id);
            let chain_cfg = ChainConfig {
                ids,
                gripper_id: Some(cfg.servo.gripper_id),
                baud: cfg.servo.baud,
                initial_angles: (0..4)
                    .map(|i| cfg.sim.q0[i] - cfg.robot.joint_offsets[i])
                    .collect(),
                joint_limits: cfg
                    .robot
                    .joint_limits
                    .iter()
                    .map(|l| (l[0], l[1]))
                    .collect(),
                // Real time: nobody audits the goal log of a long run, so
                // keep only the last seconds (memory stays flat in a soak).
                goal_log_capacity: if opts.lockstep {
                    ChainConfig::default().goal_log_capacity
                } else {
                    SIM_REALTIME_GOAL_LOG
                },
                // A real-time control thread gets simulated servos that are
                // not starved either (on the robot they are hardware).
                rt_priority: (!opts.lockstep && cfg.control_loop.rt_priority > 0)
                    .then_some(cfg.control_loop.rt_priority),
                ..ChainConfig::default()
            };
            let time: Arc<dyn ibvs_sim::TimeSource> = clock.clone();
            let chain = MockChain::spawn(chain_cfg, time)?;
            if let Some(path) = &cfg.sim.fault_plan {
                let plan = ibvs_sim::fault::FaultPlan::load(path)
                    .map_err(|e| DaemonError::Unsupported(format!("sim.fault_plan: {e}")))?;
                // Plan times are seconds after start; the chain's are the clock's.
                let t0 = clock.now();
                let handle = chain.faults();
                for f in &plan.faults {
                    handle.schedule(t0 + Duration::from_secs_f64(f.at_s), f.fault.clone());
                }
                tracing::info!(
                    "sim.fault_plan {}: {} faults scheduled",
                    path.display(),
                    plan.faults.len()
                );
            }
            dcfg.port = chain.tty_path().to_path_buf();
            dcfg.cycle_deadline_us = match opts.sim_reply_deadline {
                Some(d) => u32::try_from(d.as_micros()).unwrap_or(u32::MAX).max(1),
                None if opts.lockstep => SIM_DEADLINE_LOCKSTEP_US,
                None => dcfg.cycle_deadline_us.max(SIM_DEADLINE_REALTIME_US),
            };
            // verify_goals stays on: in lockstep it is the barrier that
            // makes the mock apply a goal before stepped time moves on.
            Some(chain)
        } else {
            None
        };
        if cfg.robot.home_at_start {
            if opts.dry_run {
                tracing::warn!("robot.home_at_start: skipped in a dry run (it would move the arm)");
            } else if opts.lockstep {
                return Err(DaemonError::Unsupported(
                    "robot.home_at_start needs real time, not --lockstep".into(),
                ));
            } else {
                let s = crate::bringup::motion::MoveSettings::from_config(cfg);
                let r = crate::bringup::motion::move_to(
                    &dcfg.port,
                    cfg,
                    "robot.home",
                    &cfg.robot.home,
                    &s,
                )
                .map_err(|e| {
                    DaemonError::Unsupported(format!("homing at start (robot.home_at_start): {e}"))
                })?;
                tracing::info!("homed in {:.1} s: q = {:?}", r.elapsed.as_secs_f64(), r.end);
            }
        }
        let mut bus: Box<dyn LoopBus> = if opts.dry_run {
            tracing::warn!("dry run: the servos are read, nothing is written to them");
            Box::new(crate::control::sink::DryRunBus::open(&dcfg)?)
        } else {
            Box::new(DynamixelBus::open(dcfg)?)
        };
        let joints_now = bus.read_state()?;

        // Vision.
        let (writer, reader) = mailbox(None);
        let frame_period = (!opts.lockstep)
            .then(|| Duration::from_secs_f64(1.0 / f64::from(cfg.camera.frame_rate.max(1))));
        let (detector, open_camera, truth_faults): (Box<dyn KeypointDetector>, CameraOpener, _) =
            match cfg.detector.kind {
                DetectorKind::Truth => {
                    let arm_state = match &chain {
                        Some(chain) => chain.arm(),
                        None => remote_arm(&cfg.sim.arm_service)?,
                    };
                    let d = TruthDetector::new(arm_state, arm, k, target);
                    let f = d.faults();
                    let cam: CameraOpener = if let (true, Some(chain)) = (opts.render, &chain) {
                        let mut sim_cfg = cfg.clone();
                        sim_cfg.camera.source = crate::config::CameraSource::Sim;
                        image_camera_opener(&sim_cfg, Some(chain), arm, &clock)?
                    } else {
                        let (clock, size) = (clock.clone(), [k.width, k.height]);
                        Box::new(move || {
                            Ok(
                                Box::new(StampCamera::new(clock.clone(), size, frame_period))
                                    as Box<dyn Camera>,
                            )
                        })
                    };
                    (Box::new(d), cam, Some(f))
                }
                DetectorKind::Onnx => {
                    let onnx = OnnxConfig::from_detector_config(&cfg.detector)
                        .and_then(|c| OnnxDetector::load(&c))
                        .map_err(|e| DaemonError::Unsupported(e.to_string()))?;
                    (
                        Box::new(onnx),
                        image_camera_opener(cfg, chain.as_ref(), arm, &clock)?,
                        None,
                    )
                }
                DetectorKind::Quad => {
                    let method = match cfg.detector.quad_method {
                        QuadMethod::Robust => crate::detect::quad::QuadMethod::Robust,
                        QuadMethod::ExtremeLines => crate::detect::quad::QuadMethod::ExtremeLines,
                    };
                    let quad = QuadDetector::new(QuadConfig::with_method(method))
                        .map_err(|e| DaemonError::Unsupported(e.to_string()))?;
                    (
                        Box::new(quad),
                        image_camera_opener(cfg, chain.as_ref(), arm, &clock)?,
                        None,
                    )
                }
                DetectorKind::Apriltag => {
                    // Ids 0–3: the four tags of the sim's four-tag scene.
                    let tags = AprilTagDetector::new(AprilTagConfig::default())
                        .map_err(|e| DaemonError::Unsupported(e.to_string()))?;
                    (
                        Box::new(tags),
                        image_camera_opener(cfg, chain.as_ref(), arm, &clock)?,
                        None,
                    )
                }
            };
        // Pixel detectors see the lens's distortion: undistort their corners
        // (the truth detector already gives exact pinhole projections).
        let detector: Box<dyn KeypointDetector> = match (
            cfg.detector.kind,
            crate::calib::LensModel::from_config(&cfg.camera.intrinsics),
        ) {
            (DetectorKind::Truth, _) | (_, None) => detector,
            (_, Some(lens)) => Box::new(crate::calib::UndistortingDetector::new(detector, lens)),
        };
        let true_error = chain
            .as_ref()
            .map(|c| TrueError::new(c.arm(), arm, k, target));
        // Fault campaign hooks: wrappers only when asked for.
        let timeout = Duration::from_millis(u64::from(cfg.camera.timeout_ms));
        let mut open_camera = match &opts.camera_faults {
            Some(h) => faulty_opener(open_camera, h.clone(), clock.clone(), timeout, cfg.sim.seed),
            None => open_camera,
        };
        let detector: Box<dyn KeypointDetector> = match &opts.detector_faults {
            Some(h) => Box::new(FaultyDetector::new(detector, h.clone())),
            None => detector,
        };
        let camera = open_camera().map_err(|e| DaemonError::Unsupported(e.to_string()))?;
        let mut pipeline = VisionPipeline::new(camera, detector, writer);
        pipeline.set_busy_work(opts.vision_load);
        pipeline.set_reopen(Reopen {
            open: open_camera,
            clock: clock.clone(),
            backoff: Duration::from_millis(u64::from(cfg.camera.reopen_backoff_ms)),
            backoff_max: Duration::from_millis(u64::from(cfg.camera.reopen_backoff_max_ms)),
            after_errors: CAMERA_REOPEN_AFTER_ERRORS,
        });
        let vision_flags = pipeline.flags();

        // Controller and goal.
        let controller = Controller::new(arm, k, limits, cfg.controller_config()?)?;
        let goal = match &cfg.ibvs.desired {
            DesiredFeatures::Joints(q_star) => {
                let (c, z) = truth::observe(&arm, &k, &target, q_star).ok_or_else(|| {
                    DaemonError::Goal(format!(
                        "the sim target is not fully in view at ibvs.desired.joints = {q_star:?}"
                    ))
                })?;
                Goal {
                    s_star: std::array::from_fn(|i| c[i / 2][i % 2]),
                    z_star: z,
                }
            }
            DesiredFeatures::Corners(c) => {
                let [sx, sy] = cfg.pixel_scale();
                let s_star =
                    std::array::from_fn(|i| c[i / 2][i % 2] * if i % 2 == 0 { sx } else { sy });
                // Z* only matters for the desired/mean interaction matrix:
                // take the target plane's depth seen from the start pose.
                let z_star =
                    truth::observe(&arm, &k, &target, &joints_now.q).map_or([0.3; 4], |(_, z)| z);
                Goal { s_star, z_star }
            }
        };

        let settings = LoopSettings {
            autostart: opts.sim || opts.autostart,
            servos_configured: !opts.dry_run,
            ..LoopSettings::from_config(cfg)
        };
        let tracker = FeatureTracker::new(
            reader,
            k,
            settings.feature_timeout,
            settings.propagate,
            settings.max_jump_px,
        );
        let mut sinks: Vec<Box<dyn StateSink>> = Vec::new();
        if let Some(s) = extra_sink {
            sinks.push(s);
        }
        if cfg.telemetry.enabled {
            let t = &cfg.telemetry;
            // Telemetry is for monitors, not safety: run without it rather
            // than not at all.
            // On its own thread: iceoryx2 allocates per loan, the control
            // thread only copies the State into a bounded queue.
            match Publisher::open(&t.service, t.subscriber_buffer, t.max_subscribers)
                .and_then(|p| BackgroundPublisher::spawn(p, TELEMETRY_QUEUE))
            {
                Ok(p) => sinks.push(Box::new(p)),
                Err(e) => tracing::warn!("telemetry disabled: {e}"),
            }
        }
        if let Some(path) = &opts.record {
            let io_err = |source| DaemonError::Io {
                what: format!("creating {}", path.display()),
                source,
            };
            let file = std::fs::File::create(path).map_err(io_err)?;
            // Buffered: one write(2) per ~64 KiB (a few hundred cycles).
            let out = std::io::BufWriter::with_capacity(64 * 1024, file);
            sinks.push(Box::new(CsvWriter::new(out).map_err(io_err)?));
        }
        // Operator socket. In sim a busy socket (another sim running) only
        // costs the operator commands; on a robot it is fatal: nobody could
        // start the loop.
        let (ctl_server, queue) = if cfg.ctl.enabled {
            match CtlServer::spawn(&cfg.ctl) {
                Ok((server, queue)) => (Some(server), Some(queue)),
                Err(e) if sim => {
                    tracing::warn!("operator socket disabled: {e}");
                    (None, None)
                }
                Err(e) => return Err(DaemonError::Ctl(e)),
            }
        } else {
            (None, None)
        };
        let (loop_vision, thread_vision) = if opts.lockstep {
            (Some(pipeline), None)
        } else {
            (None, Some(pipeline))
        };
        let control = ControlLoop::new(LoopParts {
            clock: clock.clone(),
            bus,
            tracker,
            vision: loop_vision,
            vision_flags: vision_flags.clone(),
            controller,
            goal,
            sink: Box::new(sinks),
            commands: queue,
            settings,
        });
        Ok(Daemon {
            control,
            clock,
            vision: thread_vision,
            chain,
            joint_ids: cfg.servo.ids,
            truth_faults,
            ctl_server,
            loop_cfg: cfg.control_loop.clone(),
            true_error,
            vision_flags,
        })
    }

    /// The mock servo chain, in sim.
    pub fn chain(&self) -> Option<&MockChain> {
        self.chain.as_ref()
    }

    /// The truth detector's fault hook, when it is the detector.
    pub fn truth_faults(&self) -> Option<&TruthFaults> {
        self.truth_faults.as_ref()
    }

    /// The operator socket, when it is open.
    pub fn ctl_socket(&self) -> Option<&std::path::Path> {
        self.ctl_server.as_ref().map(CtlServer::socket_path)
    }

    /// Sim only: the true feature error now (px at the detector's
    /// resolution): the target projected exactly at the mock arm's true
    /// joints against the current s*, whatever the detector reports.
    pub fn true_error_px(&self) -> Option<f64> {
        self.true_error
            .as_ref()?
            .error_px(&self.control.goal().s_star)
    }

    /// Sim only: the true-error probe (exact target corners at the true
    /// joints).
    pub fn true_error(&self) -> Option<&TrueError> {
        self.true_error.as_ref()
    }

    /// The vision side's fault flags and counters (camera errors, reopens).
    pub fn vision_flags(&self) -> &VisionFlags {
        &self.vision_flags
    }

    /// The shared clock.
    pub fn clock(&self) -> &Arc<dyn Clock> {
        &self.clock
    }

    /// Snapshots of the mock's joint servos (sim only).
    pub fn servo_snapshots(&self) -> Vec<ServoSnapshot> {
        self.chain.as_ref().map_or_else(Vec::new, |c| {
            self.joint_ids
                .iter()
                .filter_map(|id| c.servo_snapshot(*id))
                .collect()
        })
    }

    /// Run: vision thread (real time), real-time settings on the calling
    /// (control) thread, the loop until `until` or `stop`, then zero
    /// velocity on every joint.
    pub fn run(mut self, until: StopAfter, stop: &AtomicBool) -> Result<RunSummary, DaemonError> {
        let thread: Option<VisionThread> = match self.vision.take() {
            Some(p) => Some(vision::spawn(p).map_err(|source| DaemonError::Io {
                what: "spawning the vision thread".into(),
                source,
            })?),
            None => None,
        };
        for w in rt::apply_to_current_thread(&self.loop_cfg) {
            tracing::warn!("{w}");
        }
        let result = self.control.run(until, stop);
        let frames = thread.and_then(|t| t.stop()).map_or(0, |p| p.frames());
        result?;
        Ok(RunSummary {
            stats: self.control.stats().clone(),
            final_servos: self.servo_snapshots(),
            frames,
            final_true_error_px: self.true_error_px(),
        })
    }
}
