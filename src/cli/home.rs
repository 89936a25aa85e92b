//! `ibvsd home`, `ibvsd park`, `ibvsd gripper open|close`: slow
//! position-mode moves to the configured poses, and the gripper.

use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, ValueEnum};
use ibvsd::bringup::{gripper, motion};
use ibvsd::config::Config;

use crate::Outcome;

/// Where the servos are.
#[derive(Debug, Args)]
pub struct BusArgs {
    /// Config file; default /etc/ibvsd/ibvsd.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Serial device (overrides servo.port), e.g. a mock's
    /// `ibvs-sim servos --link /tmp/omx`.
    #[arg(long)]
    port: Option<PathBuf>,
}

impl BusArgs {
    fn load(&self) -> Result<(Config, PathBuf), crate::Failure> {
        let cfg = Config::load(
            self.config
                .clone()
                .unwrap_or_else(|| PathBuf::from(crate::DEFAULT_CONFIG)),
        )?;
        let port = self.port.clone().unwrap_or_else(|| cfg.servo.port.clone());
        Ok((cfg, port))
    }
}

/// `ibvsd home` / `ibvsd park`.
#[derive(Debug, Args)]
pub struct MoveArgs {
    #[command(flatten)]
    bus: BusArgs,
}

/// Which pose.
#[derive(Debug, Clone, Copy)]
pub enum Pose {
    /// robot.home
    Home,
    /// robot.park
    Park,
}

impl MoveArgs {
    pub fn run(self, pose: Pose) -> Outcome {
        let (cfg, port) = self.bus.load()?;
        let (key, target) = match pose {
            Pose::Home => ("robot.home", cfg.robot.home),
            Pose::Park => ("robot.park", cfg.robot.park),
        };
        let settings = motion::MoveSettings::from_config(&cfg);
        println!(
            "moving to {key} = {target:?} rad at {:.2} rad/s, {:.2} rad/s² (position mode) on {}",
            settings.speed,
            settings.acceleration,
            port.display()
        );
        let r =
            motion::move_to(&port, &cfg, key, &target, &settings).map_err(anyhow::Error::from)?;
        println!(
            "arrived in {:.1} s: q = {:?} rad, errors {:?} rad; joints back in velocity mode, torque on",
            r.elapsed.as_secs_f64(),
            r.end.map(|v| (v * 1e4).round() / 1e4),
            r.errors.map(|v| (v * 1e4).round() / 1e4)
        );
        Ok(())
    }
}

/// `ibvsd gripper open|close`.
#[derive(Debug, Args)]
pub struct GripperArgs {
    /// open or close.
    action: GripperAction,
    #[command(flatten)]
    bus: BusArgs,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum GripperAction {
    Open,
    Close,
}

impl GripperArgs {
    pub fn run(self) -> Outcome {
        let (cfg, port) = self.bus.load()?;
        let open = matches!(self.action, GripperAction::Open);
        let r =
            gripper::set(&port, &cfg, open, Duration::from_secs(5)).map_err(anyhow::Error::from)?;
        println!(
            "gripper {} ({}): goal {} ticks, present {} ticks",
            if open { "open" } else { "closed" },
            cfg.servo.gripper_id,
            r.goal,
            r.present
        );
        Ok(())
    }
}
