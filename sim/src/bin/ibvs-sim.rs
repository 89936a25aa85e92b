//! `ibvs-sim`: the simulator as its own process (mock servo chain on a pty).
//!
//! `ibvs-sim servos [--ids 11,12,13,14,15] [--baud 1000000] [--link PATH]
//! [--watchdog-realtime] [--pace] [--faults PLAN]` prints the pty slave path
//! on stdout (one line), optionally links PATH to it, and serves until
//! SIGINT/SIGTERM. Unless `--no-arm-service`, it also publishes the mock
//! arm's true joint state every millisecond on the iceoryx2 service
//! `--arm-service` (default `ibvs-sim/arm`, see `ibvs_sim::arm_service`).

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, Subcommand};
use ibvs_sim::SystemMonotonic;
use ibvs_sim::arm_service::{ArmPublisher, DEFAULT_SERVICE};
use ibvs_sim::fault::FaultPlan;
use ibvs_sim::servos::{ChainConfig, MockChain};

#[derive(Debug, Parser)]
#[command(
    name = "ibvs-sim",
    version,
    about = "Simulator parts of ibvsd as standalone processes"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Serve a mock XM430 chain (Protocol 2.0) on a pseudo-terminal.
    Servos {
        /// Servo ids, comma separated (joints in order, then the gripper).
        #[arg(long, value_delimiter = ',', default_value = "11,12,13,14,15")]
        ids: Vec<u8>,
        /// Gripper id (must be among --ids); `none` for no gripper.
        #[arg(long, default_value = "15")]
        gripper: String,
        /// Baud rate the servos are configured for.
        #[arg(long, default_value_t = 1_000_000)]
        baud: u32,
        /// Make PATH a symlink to the pty slave (removed on exit).
        #[arg(long)]
        link: Option<PathBuf>,
        /// Real-time bus timing: honour Return Delay Time with real sleeps
        /// (the watchdog and motion always run on the monotonic clock here).
        #[arg(long, alias = "realtime-delays")]
        watchdog_realtime: bool,
        /// Pace replies at the wire time of the baud rate (10 bits/byte).
        #[arg(long)]
        pace: bool,
        /// Return Delay Time the servos start with (2 µs units).
        #[arg(long, default_value_t = 0)]
        return_delay: u8,
        /// Initial joint angles in rad, comma separated.
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        angles: Vec<f64>,
        /// Fault plan (TOML if the name ends in .toml, else JSON).
        #[arg(long)]
        faults: Option<PathBuf>,
        /// Do not publish the true joint state over iceoryx2.
        #[arg(long)]
        no_arm_service: bool,
        /// iceoryx2 service name for the true joint state.
        #[arg(long, default_value = DEFAULT_SERVICE)]
        arm_service: String,
    },
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    // iceoryx2 logs to stderr itself; keep it to errors unless IOX2_LOG_LEVEL says otherwise.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match cli.cmd {
        Cmd::Servos {
            ids,
            gripper,
            baud,
            link,
            watchdog_realtime,
            pace,
            return_delay,
            angles,
            faults,
            no_arm_service,
            arm_service,
        } => {
            let gripper_id = match gripper.as_str() {
                "none" => None,
                g => Some(
                    g.parse::<u8>()
                        .with_context(|| format!("--gripper {g:?} is not an id or `none`"))?,
                ),
            };
            let gripper_id = gripper_id.filter(|g| ids.contains(g));
            let joint_ids: Vec<u8> = ids
                .iter()
                .copied()
                .filter(|i| Some(*i) != gripper_id)
                .collect();
            let n_joints = joint_ids.len();
            let mut initial_angles = angles;
            initial_angles.resize(n_joints, 0.0);
            let cfg = ChainConfig {
                ids,
                gripper_id,
                baud,
                pace_wire: pace,
                realtime_delays: watchdog_realtime,
                initial_angles,
                return_delay,
                link,
                ..ChainConfig::default()
            };
            let plan = faults
                .as_deref()
                .map(FaultPlan::load)
                .transpose()
                .context("loading --faults")?;
            let (tx, rx) = mpsc::channel();
            ctrlc::set_handler(move || {
                let _ = tx.send(());
            })
            .context("installing the SIGINT/SIGTERM handler")?;
            let chain = MockChain::spawn(cfg, Arc::new(SystemMonotonic::new()))
                .context("starting the mock servo chain")?;
            if let Some(plan) = &plan {
                chain.faults().load_plan(plan);
            }
            // The arm service is an extra: a failure (say, another mock
            // already publishes on the name) is reported, not fatal.
            let publisher = if no_arm_service {
                None
            } else {
                ArmPublisher::open(&arm_service)
                    .inspect_err(|e| {
                        eprintln!("ibvs-sim: not publishing the arm state: {e}");
                    })
                    .ok()
            };
            {
                let mut out = std::io::stdout().lock();
                writeln!(out, "{}", chain.tty_path().display())?;
                out.flush()?;
            }
            let stop = AtomicBool::new(false);
            let served = std::thread::scope(|scope| -> anyhow::Result<()> {
                if let Some(publisher) = publisher {
                    let (chain, stop, joint_ids) = (&chain, &stop, &joint_ids);
                    std::thread::Builder::new()
                        .name("arm-service".into())
                        .spawn_scoped(scope, move || {
                            publish_loop(publisher, chain, joint_ids, stop)
                        })
                        .context("spawning the arm-service thread")?;
                }
                let _ = rx.recv();
                stop.store(true, Ordering::Release);
                Ok(())
            });
            chain.shutdown();
            served
        }
    }
}

/// Publish the true joint state about every millisecond until `stop`.
/// Errors are reported once per second at most and never end the mock.
fn publish_loop(
    mut publisher: ArmPublisher,
    chain: &MockChain,
    joint_ids: &[u8],
    stop: &AtomicBool,
) {
    let mut failures = 0u64;
    let mut last_report: Option<std::time::Instant> = None;
    while !stop.load(Ordering::Acquire) {
        if let Err(e) = publisher.publish_chain(chain, joint_ids) {
            failures += 1;
            if last_report.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                eprintln!("ibvs-sim: arm service: {e} ({failures} failures so far)");
                last_report = Some(std::time::Instant::now());
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}
