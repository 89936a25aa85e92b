//! `ibvsd`: the daemon's command-line entry point.
//!
//! Each subcommand is a variant of [`Command`] with its own argument struct
//! and a `run` function returning [`Outcome`]; adding one (run, detect,
//! render, dataset, eval, ctl ...) is a variant, a struct and a match arm.
//! Exit codes: 0 success, 1 runtime failure, 2 bad configuration or usage
//! (clap also uses 2 for usage errors). Errors are printed as one
//! `error: ...` line on stderr, never as a panic or a backtrace.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

mod cli;
use ibvsd::config::{Config, ConfigError};
use tracing_subscriber::EnvFilter;

/// Image-based visual servoing daemon for the OpenMANIPULATOR-X.
#[derive(Debug, Parser)]
#[command(name = "ibvsd", version, about, long_about = None)]
struct Cli {
    /// Log filter (tracing EnvFilter syntax), overriding RUST_LOG; e.g.
    /// `info`, `ibvsd=debug`.
    #[arg(long, global = true, value_name = "FILTER")]
    log: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Parse and validate a config file; print it with every default filled in.
    CheckConfig(CheckConfigArgs),
    /// Run the paper's IBVS experiment on the kinematic simulator (true
    /// depths, exact features) and print the error decay.
    Experiment(ExperimentArgs),
    /// Run a keypoint detector on images; one JSON line per image.
    Detect(cli::detect::DetectArgs),
    /// Render a simulated camera frame at given joints, with ground truth.
    Render(cli::render::RenderArgs),
    /// Dataset tools: generate, split, label, augment.
    Dataset(cli::dataset::DatasetArgs),
    /// Evaluate a keypoint detector on a labelled dataset or the frozen
    /// test set: per-coordinate MAE (relative and px), failures, latency.
    Eval(cli::eval::EvalArgs),
    /// Send an operator command to the running daemon over its Unix socket
    /// and print the reply (JSON). Exit 0 if accepted, 1 if refused or the
    /// daemon is unreachable, 2 on usage or config errors.
    Ctl(CtlArgs),
    /// Run the daemon: control loop, vision, servo bus (or the simulator).
    Run(RunArgs),
    /// Timing benchmark: the real-time sim's control loop against a bare
    /// clock_nanosleep timer at the same period, in the same run.
    BenchLoop(BenchLoopArgs),
    /// Bring-up calibration: camera intrinsics, hand-eye (camera mount),
    /// table plane, and simulated data sets to prove them on.
    Calibrate(cli::calibrate::CalibrateArgs),
    /// Move slowly (position mode) to robot.home, then back to velocity mode.
    Home(cli::home::MoveArgs),
    /// Move slowly (position mode) to robot.park, then back to velocity mode.
    Park(cli::home::MoveArgs),
    /// Open or close the gripper (id servo.gripper_id, current-based
    /// position mode).
    Gripper(cli::home::GripperArgs),
    /// Pre-flight checks of the robot machine (serial port, FTDI latency,
    /// servos, camera, real-time limits, ONNX Runtime, iceoryx2): ok /
    /// problem / how to fix. Exit 1 when there is a problem.
    Doctor(cli::doctor::DoctorArgs),
}

/// Why a subcommand failed, and with which exit code.
#[derive(Debug)]
enum Failure {
    /// The configuration is invalid (exit 2).
    Config(ConfigError),
    /// Anything else (exit 1).
    Runtime(anyhow::Error),
    /// Already reported on stdout/stderr; exit 1 (e.g. the daemon refused
    /// an operator command).
    Refused,
    /// Already reported on stderr; exit 2.
    Usage,
}

impl From<ConfigError> for Failure {
    fn from(e: ConfigError) -> Self {
        Failure::Config(e)
    }
}

impl From<ibvsd::calib::CalibError> for Failure {
    fn from(e: ibvsd::calib::CalibError) -> Self {
        match e {
            ibvsd::calib::CalibError::Config(c) => Failure::Config(c),
            e => Failure::Runtime(e.into()),
        }
    }
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Runtime(e)
    }
}

type Outcome = Result<(), Failure>;

impl Command {
    fn run(self) -> Outcome {
        match self {
            Command::CheckConfig(args) => args.run(),
            Command::Experiment(args) => args.run(),
            Command::Detect(args) => args.run(),
            Command::Render(args) => args.run(),
            Command::Dataset(args) => args.run(),
            Command::Eval(args) => args.run(),
            Command::Ctl(args) => args.run(),
            Command::Run(args) => args.run(),
            Command::BenchLoop(args) => args.run(),
            Command::Calibrate(args) => args.run(),
            Command::Home(args) => args.run(cli::home::Pose::Home),
            Command::Park(args) => args.run(cli::home::Pose::Park),
            Command::Gripper(args) => args.run(),
            Command::Doctor(args) => args.run(),
        }
    }
}

#[derive(Debug, Args)]
struct CheckConfigArgs {
    /// The TOML config file.
    file: PathBuf,
}

impl CheckConfigArgs {
    fn run(self) -> Outcome {
        let config = Config::load(&self.file)?;
        tracing::debug!(file = %self.file.display(), "config is valid");
        let text = config.to_toml_string()?;
        let unset = config.unset_optional_keys();
        if !unset.is_empty() {
            println!("# Unset optional keys: {}", unset.join(", "));
        }
        print!("{text}");
        Ok(())
    }
}

#[derive(Debug, Args)]
struct ExperimentArgs {
    /// Config file; default: the embedded simulator config (config/sim.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Number of control iterations (the paper: 1500 at dt = 0.005 s).
    #[arg(long, default_value_t = 1500)]
    iterations: usize,
    /// Override the law of the config (`task` or `paper`).
    #[arg(long, value_parser = ["task", "paper"])]
    law: Option<String>,
}

impl ExperimentArgs {
    fn run(self) -> Outcome {
        let config = match &self.config {
            Some(path) => Config::load(path)?,
            None => Config::embedded_sim()?,
        };
        let mut exp = config
            .experiment(self.iterations)
            .map_err(|e| Failure::Runtime(e.into()))?;
        match self.law.as_deref() {
            Some("task") => exp.law = ibvsd::ibvs::Law::Task,
            Some("paper") => exp.law = ibvsd::ibvs::Law::Paper,
            _ => {}
        }
        let result = ibvsd::experiment::run(&exp).map_err(|e| Failure::Runtime(e.into()))?;
        let k = &exp.intrinsics;
        println!(
            "IBVS experiment: {:?} law, {:?} interaction matrix, lambda = {}, dt = {} s, {} iterations, {}x{} px",
            exp.law, exp.variant, exp.lambda, exp.dt, exp.iterations, k.width, k.height
        );
        println!("q0 = {:?}  q* = {:?}", exp.q0, exp.q_star);
        println!("{:>8} {:>12} {:>14}", "t (s)", "|e| (px)", "exp(-lambda t)");
        let e0 = result.error_norms[0];
        let t_end = exp.dt * exp.iterations as f64;
        let mut t = 0.0;
        while t <= t_end + 1e-9 {
            if let Some(e) = result.error_at(t, exp.dt) {
                println!("{t:>8.2} {e:>12.4} {:>14.4}", e0 * (-exp.lambda * t).exp());
            }
            t += 0.5;
        }
        let last = result.error_norms.last().copied().unwrap_or(f64::NAN);
        println!("final |e| = {last:.4} px; q_final = {:?}", result.q_final);
        println!(
            "joint held by a limit in {} steps, speed saturated in {} steps",
            result.held_steps, result.saturated_steps
        );
        Ok(())
    }
}

#[derive(Debug, Args)]
struct CtlArgs {
    /// The daemon's socket; default: `ctl.socket` of --config, else
    /// /run/ibvsd/ctl.sock.
    #[arg(long, value_name = "PATH")]
    socket: Option<PathBuf>,
    /// Config file to take `ctl.socket` from.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Talk to the simulator daemon (`ibvsd run --sim`): the embedded sim
    /// config's `ctl.socket`. Without --socket, --config or --sim the
    /// robot's socket is tried first, then the sim's.
    #[arg(long, conflicts_with_all = ["socket", "config"])]
    sim: bool,
    /// How long to wait for the reply, in seconds.
    #[arg(long, default_value_t = 3.0, value_name = "SECONDS")]
    timeout: f64,
    #[command(subcommand)]
    verb: CtlVerb,
}

#[derive(Debug, Subcommand)]
enum CtlVerb {
    /// Begin (or resume) servoing.
    Start,
    /// Stop servoing (zero velocity, idle).
    Stop,
    /// Zero velocity, stay ready to resume.
    Hold,
    /// Take the currently seen corners as the desired ones.
    Teach,
    /// Print the daemon's state (pretty JSON).
    Status,
    /// Set the desired corners: `u1,v1,u2,v2,u3,v3,u4,v4` (pixels).
    SetDesired {
        /// Eight finite numbers separated by commas.
        #[arg(value_parser = parse_corners, allow_hyphen_values = true)]
        corners: [[f64; 2]; 4],
    },
}

/// `u1,v1,...,u4,v4` → four `[u, v]` corners.
fn parse_corners(s: &str) -> Result<[[f64; 2]; 4], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 8 {
        return Err(format!(
            "expected 8 comma-separated numbers u1,v1,u2,v2,u3,v3,u4,v4, got {}",
            parts.len()
        ));
    }
    let mut out = [[0.0; 2]; 4];
    for (k, p) in parts.iter().enumerate() {
        let x: f64 = p
            .parse()
            .map_err(|_| format!("value {} (`{p}`) is not a number", k + 1))?;
        if !x.is_finite() {
            return Err(format!("value {} (`{p}`) is not finite", k + 1));
        }
        out[k / 2][k % 2] = x;
    }
    Ok(out)
}

impl CtlArgs {
    fn run(self) -> Outcome {
        use ibvsd::ctl::Request;
        let sockets = match (self.socket, &self.config, self.sim) {
            (Some(s), _, _) => vec![s],
            (None, Some(file), _) => vec![Config::load(file)?.ctl.socket],
            (None, None, true) => vec![Config::embedded_sim()?.ctl.socket],
            (None, None, false) => {
                let robot = ibvsd::config::CtlConfig::default().socket;
                let sim = Config::embedded_sim()?.ctl.socket;
                if robot == sim {
                    vec![robot]
                } else {
                    vec![robot, sim]
                }
            }
        };
        if !(self.timeout.is_finite() && self.timeout > 0.0 && self.timeout <= 3600.0) {
            eprintln!(
                "error: --timeout must be in (0, 3600] seconds, got {}",
                self.timeout
            );
            return Err(Failure::Usage);
        }
        let request = match self.verb {
            CtlVerb::Start => Request::Start,
            CtlVerb::Stop => Request::Stop,
            CtlVerb::Hold => Request::Hold,
            CtlVerb::Teach => Request::Teach,
            CtlVerb::Status => Request::Status,
            CtlVerb::SetDesired { corners } => Request::SetDesired { corners },
        };
        let timeout = std::time::Duration::from_secs_f64(self.timeout);
        let reply = request_first_answering(&sockets, &request, timeout)?;
        let text = if matches!(request, Request::Status) {
            serde_json::to_string_pretty(&reply)
        } else {
            serde_json::to_string(&reply)
        }
        .map_err(anyhow::Error::from)?;
        println!("{text}");
        if reply.ok {
            Ok(())
        } else {
            Err(Failure::Refused)
        }
    }
}

/// Send `request` to the first of `sockets` where a daemon listens. A
/// socket with no daemon behind it (missing, stale) passes on to the
/// next; any other failure (permission, timeout, bad reply) is that
/// daemon's answer. None listening: an error naming every socket tried.
fn request_first_answering(
    sockets: &[PathBuf],
    request: &ibvsd::ctl::Request,
    timeout: std::time::Duration,
) -> Result<ibvsd::ctl::Reply, Failure> {
    use ibvsd::ctl::{self, CtlError};
    let mut absent = Vec::new();
    for socket in sockets {
        match ctl::request(socket, request, timeout) {
            Ok(reply) => return Ok(reply),
            Err(e @ CtlError::NotRunning { .. }) if sockets.len() > 1 => absent.push(e.to_string()),
            Err(e) => return Err(anyhow::Error::from(e).into()),
        }
    }
    Err(anyhow::anyhow!(
        "no ibvsd answers on any socket tried: {} (pick one with --socket, --config or --sim)",
        absent.join("; ")
    )
    .into())
}

/// Default config of the daemon on a robot.
pub(crate) const DEFAULT_CONFIG: &str = "/etc/ibvsd/ibvsd.toml";

#[derive(Debug, Args)]
struct RunArgs {
    /// Config file; default /etc/ibvsd/ibvsd.toml, or with --sim the
    /// embedded simulator config.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulate: mock servo chain on a pty (the real driver talks to it)
    /// and the sim camera/truth detector; servoing starts at once.
    #[arg(long)]
    sim: bool,
    /// Stepped clock: each cycle advances exactly one period, vision runs
    /// synchronously every sim.render_every cycles, no sleeping.
    #[arg(long, requires = "sim")]
    lockstep: bool,
    /// Stop after this many seconds (loop time), > 0.
    #[arg(
        long,
        conflicts_with = "iterations",
        value_name = "S",
        allow_negative_numbers = true,
        value_parser = positive_seconds
    )]
    duration: Option<f64>,
    /// Stop after this many control cycles, ≥ 1.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    iterations: Option<u64>,
    /// Write every cycle's State as CSV.
    #[arg(long, value_name = "FILE.csv")]
    record: Option<PathBuf>,
    /// At the end of the run, write the paper's Figs 3 and 4, camera twist,
    /// joint velocities and mode (PNG and SVG) into DIR, from the --record
    /// CSV (DIR/run.csv without --record).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Start servoing at once instead of waiting for `ctl start`.
    #[arg(long)]
    autostart: bool,
    /// With the truth detector, render the sim camera's frames anyway
    /// (realistic vision load; the truth detector ignores the pixels).
    #[arg(long, requires = "sim")]
    render: bool,
    /// Read the servos, run and publish everything, write nothing to the
    /// servos (first run on a real arm: watch the commanded rates).
    #[arg(long)]
    dry_run: bool,
    /// Override detector.kind of the config. `apriltag` with --sim switches
    /// the sim scene to the four-tag target; `onnx` without a model in the
    /// config uses the installed, else the shipped model.
    #[arg(long, value_enum, value_name = "KIND")]
    detector: Option<DetectorArg>,
}

/// `ibvsd run --detector`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum DetectorArg {
    /// Exact projected corners (sim only): control apart from perception.
    Truth,
    /// Classical quadrilateral finder on the frames.
    Quad,
    /// AprilTags (the sim's four-tag scene).
    Apriltag,
    /// The keypoint network through ONNX Runtime.
    Onnx,
}

impl RunArgs {
    /// Apply `--detector` to the loaded config and check the result.
    fn apply_detector(&self, config: &mut Config) -> Outcome {
        use ibvsd::config::{CameraSource, DetectorKind, SimTarget};
        let Some(kind) = self.detector else {
            return Ok(());
        };
        config.detector.kind = match kind {
            DetectorArg::Truth => DetectorKind::Truth,
            DetectorArg::Quad => DetectorKind::Quad,
            DetectorArg::Apriltag => DetectorKind::Apriltag,
            DetectorArg::Onnx => DetectorKind::Onnx,
        };
        let sim_camera = config.camera.source == CameraSource::Sim;
        match kind {
            DetectorArg::Apriltag if sim_camera => config.sim.target = SimTarget::Apriltags,
            DetectorArg::Truth if !sim_camera => {
                eprintln!(
                    "error: --detector truth needs the simulated camera (camera.source = \"sim\"); \
                     this config's camera is {:?}",
                    config.camera.source
                );
                return Err(Failure::Usage);
            }
            _ => {}
        }
        config.validate("--detector")?;
        Ok(())
    }
}

/// `--duration`: a finite number of seconds > 0 (0, negative, NaN and
/// infinity are usage errors, exit 2, like every other bad argument).
fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 => Ok(s),
        Ok(s) => Err(format!("{s} is not a run length; give seconds > 0")),
        Err(e) => Err(format!("not a number of seconds ({e})")),
    }
}

/// The first line of the run summary: which detector ran, on what.
fn detector_line(config: &Config) -> String {
    use ibvsd::config::{DetectorKind, QuadMethod, SimTarget};
    let d = &config.detector;
    match d.kind {
        DetectorKind::Truth => {
            "detector: truth (exact projected corners, no image processing)".to_owned()
        }
        DetectorKind::Onnx => {
            let model = match ibvsd::detect::model_lookup::resolve(d.model.as_deref()) {
                Ok((p, _)) => p.display().to_string(),
                Err(e) => e.to_string(),
            };
            format!("detector: onnx ({model})")
        }
        DetectorKind::Quad => format!(
            "detector: quad ({})",
            match d.quad_method {
                QuadMethod::Robust => "robust",
                QuadMethod::ExtremeLines => "extreme-lines",
            }
        ),
        DetectorKind::Apriltag => format!(
            "detector: apriltag (tag36h11, ids 0-3{})",
            if config.sim.target == SimTarget::Apriltags {
                ", sim four-tag scene"
            } else {
                ""
            }
        ),
    }
}

/// `run --plot`: the figures of the run's CSV, the threshold from its config.
fn plot_run(config: &Config, csv: &std::path::Path, dir: &std::path::Path) -> Outcome {
    use ibvsd::telemetry::plot::{PlotOptions, plot_csv};
    let [sx, sy] = config.pixel_scale();
    let scale = (sx * sy).sqrt();
    let opts = PlotOptions {
        image_size: config.camera.image_size(),
        threshold_px: config.ibvs.convergence_px * scale,
        threshold_source: format!(
            "config of this run: ibvs.convergence_px {} × pixel scale {scale}",
            config.ibvs.convergence_px
        ),
    };
    let files = plot_csv(csv, dir, &opts).map_err(anyhow::Error::from)?;
    println!(
        "plots: {} files in {} (from {})",
        files.len(),
        dir.display(),
        csv.display()
    );
    Ok(())
}

/// The run summary's convergence line.
fn convergence_line(stats: &ibvsd::control::stats::LoopStats, threshold_px: f64) -> String {
    use ibvsd::telemetry::Mode;
    let last = ibvsd::control::supervisor::mode_name(Mode::from_u8(stats.last_mode));
    match stats.first_converged {
        Some((cycle, t)) => format!(
            "mode at the end: {last}; converged at cycle {cycle}, t = {:.3} s (|e| < {threshold_px} px at the intrinsics' resolution)",
            t.as_secs_f64()
        ),
        None => format!("mode at the end: {last}; never converged (|e| < {threshold_px} px)"),
    }
}

impl RunArgs {
    fn run(self) -> Outcome {
        use ibvsd::control::StopAfter;
        let mut config = match (&self.config, self.sim) {
            (Some(path), _) => Config::load(path)?,
            (None, true) => Config::embedded_sim()?,
            (None, false) => Config::load(DEFAULT_CONFIG)?,
        };
        self.apply_detector(&mut config)?;
        // Check the plot folder before the run, not after it.
        let record = match (&self.plot, &self.record) {
            (Some(dir), record) => {
                ibvsd::telemetry::plot::prepare_out_dir(dir).map_err(anyhow::Error::from)?;
                Some(record.clone().unwrap_or_else(|| dir.join("run.csv")))
            }
            (None, record) => record.clone(),
        };
        let until = match (self.duration, self.iterations) {
            (Some(d), _) => StopAfter::Duration(std::time::Duration::from_secs_f64(d)),
            (None, Some(n)) => StopAfter::Iterations(n),
            (None, None) => StopAfter::Never,
        };
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        {
            let stop = stop.clone();
            // systemd hears STOPPING=1 at the signal, not only once the loop
            // has wound down (the handler runs on ctrlc's own thread).
            let notifier = ibvsd::sdnotify::Notifier::from_env();
            ctrlc::set_handler(move || {
                if let Some(n) = &notifier {
                    n.stopping();
                }
                stop.store(true, std::sync::atomic::Ordering::Release);
            })
            .map_err(|e| anyhow::anyhow!("installing the SIGINT/SIGTERM handler: {e}"))?;
        }
        let opts = ibvsd::daemon::RunOptions {
            sim: self.sim,
            lockstep: self.lockstep,
            autostart: self.autostart,
            record: record.clone(),
            render: self.render,
            dry_run: self.dry_run,
            ..Default::default()
        };
        let daemon = ibvsd::daemon::Daemon::build(&config, &opts, None)
            .map_err(|e| Failure::Runtime(e.into()))?;
        tracing::info!(
            "running: sim = {}, lockstep = {}, {:?}",
            self.sim,
            self.lockstep,
            until
        );
        let summary = daemon
            .run(until, &stop)
            .map_err(|e| Failure::Runtime(e.into()))?;
        println!("{}", detector_line(&config));
        println!("{}", summary.stats.report());
        println!(
            "{}",
            convergence_line(&summary.stats, config.ibvs.convergence_px)
        );
        if let Some(e) = summary.final_true_error_px {
            println!(
                "sim: final true feature error {e:.3} px (exact projection at the true joints vs s*)"
            );
        }
        if let (Some(dir), Some(csv)) = (&self.plot, &record) {
            plot_run(&config, csv, dir)?;
        }
        if !summary.final_servos.is_empty() {
            let goals: Vec<String> = summary
                .final_servos
                .iter()
                .map(|s| format!("{}={}", s.id, s.goal_velocity))
                .collect();
            println!(
                "sim: final goal velocity (register units) {}",
                goals.join(" ")
            );
        }
        Ok(())
    }
}

#[derive(Debug, Args)]
struct BenchLoopArgs {
    /// Config file; default the embedded simulator config.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seconds to run.
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Extra busy CPU per vision frame after rendering, ms (stands in for
    /// inference; rendering alone is ~30 ms of CPU per frame).
    #[arg(long, default_value_t = 0.0)]
    vision_load_ms: f64,
    /// SCHED_FIFO priority for the control thread and the bare timer
    /// alike (overrides loop.rt_priority; needs root or CAP_SYS_NICE), to
    /// measure the deployment setting (config/omx.toml uses 80).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=99))]
    rt_priority: Option<u8>,
}

impl BenchLoopArgs {
    fn run(self) -> Outcome {
        let mut config = match &self.config {
            Some(path) => Config::load(path)?,
            None => Config::embedded_sim()?,
        };
        if let Some(p) = self.rt_priority {
            config.control_loop.rt_priority = p;
        }
        let duration_ok = self.duration.is_finite() && self.duration > 0.0;
        let load_ok = self.vision_load_ms.is_finite() && self.vision_load_ms >= 0.0;
        if !(duration_ok && load_ok) {
            return Err(anyhow::anyhow!("--duration must be > 0 and --vision-load-ms ≥ 0").into());
        }
        let r = ibvsd::daemon::bench::run(
            &config,
            std::time::Duration::from_secs_f64(self.duration),
            std::time::Duration::from_secs_f64(self.vision_load_ms / 1e3),
        )
        .map_err(|e| Failure::Runtime(e.into()))?;
        print!("{}", r.table());
        Ok(())
    }
}

/// The log filter when neither `--log` nor `RUST_LOG` gives one: ONNX
/// Runtime's own INFO lines (arena growth, session options; ort forwards
/// them through tracing under the `ort` target) are noise to a user.
const DEFAULT_LOG_FILTER: &str = "info,ort=warn";

/// Logs go to stderr so that stdout stays machine-readable (check-config
/// prints TOML there). Colour only when stderr is a terminal: files, pipes
/// and journald get plain text. iceoryx2 logs to stderr itself: errors only
/// (its "no config file was loaded" warning is not for users) unless
/// `IOX2_LOG_LEVEL` says otherwise, or the user opened the logs with
/// `--log`/`RUST_LOG`, which lets its warnings through too. Under systemd
/// (`$JOURNAL_STREAM` is stderr) lines are journald's `<N>message`.
fn init_logging(filter: Option<&str>) {
    use std::io::IsTerminal;
    let env = std::env::var("RUST_LOG").ok().filter(|s| !s.is_empty());
    let opened = filter.is_some() || env.is_some();
    let iox2_level = if opened {
        iceoryx2::prelude::LogLevel::Warn
    } else {
        iceoryx2::prelude::LogLevel::Error
    };
    iceoryx2::prelude::set_log_level_from_env_or(iox2_level);
    let filter = filter.or(env.as_deref()).unwrap_or(DEFAULT_LOG_FILTER);
    let filter = EnvFilter::try_new(filter).unwrap_or_else(|e| {
        eprintln!("warning: bad log filter `{filter}` ({e}); using `{DEFAULT_LOG_FILTER}`");
        EnvFilter::new(DEFAULT_LOG_FILTER)
    });
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    if cli::journal::stderr_is_journal() {
        // Under systemd: `<N>`-prefixed plain lines, the journal stamps them.
        builder
            .with_ansi(false)
            .event_format(cli::journal::JournalFormat)
            .init();
    } else {
        builder.with_ansi(std::io::stderr().is_terminal()).init();
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.log.as_deref());
    match cli.command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Config(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
        Err(Failure::Runtime(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
        Err(Failure::Refused) => ExitCode::from(1),
        Err(Failure::Usage) => ExitCode::from(2),
    }
}
