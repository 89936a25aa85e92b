//! `ibvsd dataset …`: build training data for the keypoint CNN (generate,
//! split, label, augment); the library side is `ibvsd::dataset`.

use std::path::PathBuf;

use clap::{Args, Subcommand, ValueEnum};
use ibvsd::config::Config;
use ibvsd::dataset::DatasetError;
use ibvsd::dataset::generate::{self, GenerateOptions};

use crate::{Failure, Outcome};

#[derive(Debug, Args)]
pub struct DatasetArgs {
    #[command(subcommand)]
    command: DatasetCommand,
}

#[derive(Debug, Subcommand)]
enum DatasetCommand {
    /// Record images while the arm moves at random above the tea bag, with
    /// exact labels (the simulator; a real camera: `ibvsd run --record`).
    Generate(GenerateArgs),
}

impl DatasetArgs {
    pub fn run(self) -> Outcome {
        match self.command {
            DatasetCommand::Generate(a) => a.run(),
        }
    }
}

impl From<DatasetError> for Failure {
    fn from(e: DatasetError) -> Self {
        Failure::Runtime(e.into())
    }
}

/// Where images come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Source {
    /// The simulated arm, camera and scene (exact ground truth).
    Sim,
    /// A live V4L2 camera (not supported by this tool yet).
    V4l2,
}

/// `WxH` → (W, H).
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}`: expected WIDTHxHEIGHT, e.g. 320x180"))?;
    let p = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("`{s}`: `{t}` is not a positive integer"))
    };
    let (w, h) = (p(w)?, p(h)?);
    if w == 0 || h == 0 {
        return Err(format!("`{s}`: width and height must be positive"));
    }
    Ok((w, h))
}

#[derive(Debug, Args)]
struct GenerateArgs {
    /// Number of images.
    #[arg(long)]
    count: usize,
    /// Output folder (created; must not hold a dataset yet).
    #[arg(long)]
    out: PathBuf,
    /// Master seed: the same seed gives the same files, byte for byte.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Image size WxH (intrinsics scale with it).
    #[arg(long, default_value = "320x180", value_parser = parse_size)]
    size: (u32, u32),
    /// Config file (robot, joint limits, camera); default: embedded sim config.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Frames per random-walk trajectory (the split's grouping unit).
    #[arg(long, default_value_t = 10)]
    traj_len: usize,
    /// A new scene (table, bag look, lighting, condition) every this many
    /// frames of a trajectory; 1 = every frame (slower: a scene costs ~85 ms).
    #[arg(long, default_value_t = 5)]
    scene_every: usize,
    /// Worker threads; 0: one per core.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Image source.
    #[arg(long, value_enum, default_value = "sim")]
    source: Source,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl GenerateArgs {
    fn run(self) -> Outcome {
        if self.source == Source::V4l2 {
            return Err(DatasetError::Source {
                source_name: "v4l2".into(),
                reason: "not supported yet: record a real session with `ibvsd run --record` \
                         (or capture frames from the camera) and label them with \
                         `ibvsd dataset label`"
                    .into(),
            }
            .into());
        }
        let (config, config_name) = match &self.config {
            Some(p) => (Config::load(p)?, p.display().to_string()),
            None => (
                Config::embedded_sim()?,
                ibvsd::config::EMBEDDED_SIM_NAME.to_string(),
            ),
        };
        let opts = GenerateOptions {
            count: self.count,
            seed: self.seed,
            width: self.size.0,
            height: self.size.1,
            traj_len: self.traj_len,
            scene_every: self.scene_every,
            threads: self.threads,
            config_name,
        };
        let bar = if self.quiet {
            indicatif::ProgressBar::hidden()
        } else {
            indicatif::ProgressBar::new(self.count as u64)
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} images ({per_sec}, eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        let summary = generate::generate(&config, &opts, &self.out, &|n| bar.inc(n))?;
        bar.finish_and_clear();
        println!(
            "wrote {} images ({} trajectories) to {} in {:.1} s ({:.1} images/s); steep views {}; conditions {:?}",
            summary.images,
            summary.trajectories,
            self.out.display(),
            summary.seconds,
            summary.images as f64 / summary.seconds.max(1e-9),
            summary.steep,
            summary.conditions
        );
        Ok(())
    }
}
