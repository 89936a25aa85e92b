//! Wiring: from a [`Config`] to running parts, and the run itself.
//!
//! [`Daemon::build`] assembles named parts, each in its own module:
//! - `servos`: the servo back-end (in sim the mock chain on a pty,
//!   driven by the real [`crate::servo::DynamixelBus`]; homing at start;
//!   the dry-run bus);
//! - `perception`: detector, camera, undistortion and the vision pipeline;
//! - `goal`: the initial s* and Z*;
//! - `sinks`: State sinks (telemetry, CSV) and the operator socket.
//!
//! `--sim` starts the mock servo chain in-process on a pseudo-terminal,
//! reading the daemon's own clock (stepped in `--lockstep`): the driver's
//! bytes go over a real pty to the mock.

pub mod bench;
mod goal;
mod perception;
mod servos;
mod sinks;
mod true_error;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use ibvs_sim::servos::{MockChain, ServoSnapshot};

pub use perception::{sim_camera_on, sim_target};
pub use true_error::TrueError;

use crate::clock::{Clock, MonotonicClock, StepClock};
use crate::config::{Config, ConvertError, ServoBackend};
use crate::control::features::FeatureTracker;
use crate::control::stats::LoopStats;
use crate::control::vision::{self, VisionFlags, VisionPipeline, VisionThread};
use crate::control::{ControlLoop, LoopParts, LoopSettings, StopAfter, rt};
use crate::ctl::CtlServer;
use crate::detect::truth::TruthFaults;
use crate::ibvs::{Controller, IbvsError};
use crate::mailbox::mailbox;
use crate::telemetry::StateSink;

/// Why the daemon could not be built or run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A config section did not convert.
    #[error(transparent)]
    Convert(#[from] ConvertError),
    /// The controller refused its settings.
    #[error("controller: {0}")]
    Controller(#[from] IbvsError),
    /// The servo chain could not be opened or started.
    #[error(transparent)]
    Open(#[from] crate::servo::OpenError),
    /// A transaction of the running bus failed.
    #[error(transparent)]
    Bus(#[from] crate::servo::BusError),
    /// The mock servo chain failed.
    #[error(transparent)]
    Sim(#[from] ibvs_sim::servos::SimError),
    /// `sim.fault_plan` could not be loaded.
    #[error("sim.fault_plan {}: {source}", path.display())]
    FaultPlan {
        /// The plan file.
        path: PathBuf,
        /// Why.
        source: ibvs_sim::fault::FaultPlanError,
    },
    /// `--lockstep` without the simulated servo chain.
    #[error("--lockstep needs the simulated servo chain (--sim)")]
    LockstepNeedsSim,
    /// `robot.home_at_start` in lockstep.
    #[error("robot.home_at_start needs real time, not --lockstep")]
    HomingNeedsRealTime,
    /// Homing at start failed.
    #[error("homing at start (robot.home_at_start): {0}")]
    Homing(crate::bringup::BringupError),
    /// `camera.source = "sim"` without the simulator.
    #[error("camera.source = \"sim\" needs the simulator (--sim)")]
    SimCameraNeedsSim,
    /// `camera.source = "replay"` without a folder.
    #[error("camera.source = \"replay\" needs camera.replay_path")]
    ReplayPathMissing,
    /// The camera could not be opened (the error names the device).
    #[error(transparent)]
    Camera(#[from] crate::camera::CameraError),
    /// The detector could not be loaded (the error names the model).
    #[error(transparent)]
    Detector(#[from] crate::detect::DetectError),
    /// The truth detector without `--sim` found no external mock.
    #[error(
        "detector.kind = \"truth\" without --sim reads the true arm state of an external \
         mock (`ibvs-sim servos --arm-service {service}`, key sim.arm_service): {source}"
    )]
    NoExternalMock {
        /// The arm service looked for.
        service: String,
        /// Why it gave nothing.
        source: ibvs_sim::arm_service::ArmServiceError,
    },
    /// The external mock's arm state service failed.
    #[error(transparent)]
    ArmService(#[from] ibvs_sim::arm_service::ArmServiceError),
    /// The target is not fully in view at `ibvs.desired.joints`.
    #[error("goal: the target is not fully in view at ibvs.desired.joints = {joints:?}")]
    TargetNotInView {
        /// The configured goal joints.
        joints: [f64; 4],
    },
    /// A goal given as joints on the real robot, with no `[target]`.
    #[error(
        "goal: ibvs.desired.joints = {joints:?} needs a [target] section (the tea bag's size, \
         centre and yaw on the table) on the real robot; or give ibvs.desired.corners"
    )]
    NoTarget {
        /// The configured goal joints.
        joints: [f64; 4],
    },
    /// The operator socket could not be opened.
    #[error("operator socket: {0}")]
    Ctl(#[from] crate::ctl::CtlError),
    /// A thread or file could not be created.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// A helper thread of the run panicked.
    #[error("the {0} thread panicked")]
    ThreadPanicked(&'static str),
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
    /// [`crate::servo::DryRunBus`].
    pub dry_run: bool,
    /// Fault campaign: wrap the camera so this handle can make it stall,
    /// vanish, or deliver garbage or wrong-size frames.
    pub camera_faults: Option<ibvs_sim::camera_fault::CameraFaultHandle>,
    /// Fault campaign: wrap the detector so this handle can make it fail or
    /// swap it for another mid-run.
    pub detector_faults: Option<crate::detect::DetectorFaults>,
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

impl Daemon {
    /// Build every part from `cfg`; `extra_sink` also receives each State.
    pub fn build(
        cfg: &Config,
        opts: &RunOptions,
        extra_sink: Option<Box<dyn StateSink>>,
    ) -> Result<Daemon, DaemonError> {
        let sim = opts.sim || cfg.servo.backend == ServoBackend::Sim;
        if opts.lockstep && !sim {
            return Err(DaemonError::LockstepNeedsSim);
        }
        let clock: Arc<dyn Clock> = if opts.lockstep {
            Arc::new(StepClock::new())
        } else {
            Arc::new(MonotonicClock)
        };
        let arm = cfg.arm()?;
        let k = cfg.detector_intrinsics()?;
        let servos = servos::open(cfg, opts, sim, &clock)?;
        let (writer, reader) = mailbox(None);
        let vision = perception::build(
            &perception::VisionInputs {
                cfg,
                opts,
                chain: servos.chain.as_ref(),
                arm,
                k,
                clock: &clock,
            },
            writer,
        )?;
        let controller = Controller::new(arm, k, cfg.joint_limits()?, cfg.controller_config()?)?;
        let target = goal::goal_target(cfg, sim);
        let goal = goal::initial_goal(cfg, &arm, &k, target.as_ref(), &servos.joints_now.q)?;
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
        let sinks = sinks::state_sinks(cfg, opts, extra_sink)?;
        let (ctl_server, commands) = sinks::operator_socket(cfg, sim)?;
        // Lockstep runs vision inside the loop; real time on its own thread.
        let (loop_vision, thread_vision) = if opts.lockstep {
            (Some(vision.pipeline), None)
        } else {
            (None, Some(vision.pipeline))
        };
        let mut control = ControlLoop::new(LoopParts {
            clock: clock.clone(),
            bus: servos.bus,
            tracker,
            vision: loop_vision,
            vision_flags: vision.flags.clone(),
            controller,
            goal,
            sink: Box::new(sinks),
            commands,
            settings,
        });
        control.set_notifier(crate::sdnotify::LoopNotifier::from_env());
        Ok(Daemon {
            control,
            clock,
            vision: thread_vision,
            chain: servos.chain,
            joint_ids: cfg.servo.ids,
            truth_faults: vision.truth_faults,
            ctl_server,
            loop_cfg: cfg.control_loop.clone(),
            true_error: vision.true_error,
            vision_flags: vision.flags,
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
        // Servos started (and homed), vision up: systemd may call us ready.
        let notifier = crate::sdnotify::Notifier::from_env();
        if let Some(n) = &notifier {
            let mode = crate::control::supervisor::mode_name(self.control.mode());
            n.ready(&format!("running, {mode}"));
        }
        let result = self.control.run(until, stop);
        if let Some(n) = &notifier {
            n.stopping();
        }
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
