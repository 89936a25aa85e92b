//! `ibvsd dataset …`: build training data for the keypoint CNN (generate,
//! split, label, augment); the library side is `ibvsd::dataset`.

use std::path::PathBuf;

use clap::{Args, Subcommand, ValueEnum};
use ibvsd::config::Config;
use ibvsd::dataset::DatasetError;
use ibvsd::dataset::generate::{self, GenerateOptions};
use ibvsd::dataset::label::{self, LabelOptions};
use ibvsd::dataset::split::{self, SplitOptions};
use ibvsd::detect::quad::QuadMethod;

use crate::{Failure, Outcome};

#[derive(Debug, Args)]
pub struct DatasetArgs {
    #[command(subcommand)]
    command: DatasetCommand,
}

#[derive(Debug, Subcommand)]
enum DatasetCommand {
    /// Record images while the arm moves at random above the tea bag, with
    /// exact labels (the simulator; `--source v4l2` is not supported yet).
    Generate(GenerateArgs),
    /// Write train/test and k-fold lists to DIR/splits, grouped by trajectory.
    Split(SplitArgs),
    /// Label the tea bag's corners automatically (Canny quadrilateral) and,
    /// where DIR has ground truth, report the labeller's error.
    Label(LabelArgs),
    /// Write each image 4 times (as is, rot180, hflip, vflip) with the
    /// corners relabelled; split lists are carried over.
    Augment(AugmentArgs),
}

impl DatasetArgs {
    pub fn run(self) -> Outcome {
        match self.command {
            DatasetCommand::Generate(a) => a.run(),
            DatasetCommand::Split(a) => a.run(),
            DatasetCommand::Label(a) => a.run(),
            DatasetCommand::Augment(a) => a.run(),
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
    /// Photo bank folder (PNG/JPEG photographs, e.g. from
    /// `python -m train photos`): real photographs as table tops and on
    /// distractors, for a detector that does not learn one renderer.
    #[arg(long, value_name = "DIR")]
    photos: Option<PathBuf>,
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
                reason: "not supported yet. For real data: record the joints with `ibvsd run --record FILE.csv` \
                         while grabbing camera frames with a V4L2 tool, save the frames as \
                         DIR/images/NNNNN.png, then label them with `ibvsd dataset label DIR`"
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
            photos: self.photos.clone(),
        };
        let bar = progress_bar(Some(self.count), self.quiet, "images");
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

/// A progress bar on stderr: with a length when it is known, else a
/// counter.
pub(crate) fn progress_bar(len: Option<usize>, quiet: bool, what: &str) -> indicatif::ProgressBar {
    let (bar, template) = match (quiet, len) {
        (true, _) => return indicatif::ProgressBar::hidden(),
        (false, Some(n)) => (
            indicatif::ProgressBar::new(n as u64),
            format!(
                "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {what} ({{per_sec}}, eta {{eta}})"
            ),
        ),
        (false, None) => (
            indicatif::ProgressBar::new_spinner(),
            format!("{{elapsed_precise}} {{spinner}} {{pos}} {what} ({{per_sec}})"),
        ),
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar
}

pub(crate) fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> Outcome {
    let mut text = serde_json::to_string_pretty(value).map_err(anyhow::Error::from)?;
    text.push('\n');
    std::fs::write(path, text)
        .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))?;
    Ok(())
}

#[derive(Debug, Args)]
struct SplitArgs {
    /// The dataset folder (needs frames.csv for the trajectories).
    dir: PathBuf,
    /// Fraction of frames in the test set.
    #[arg(long, default_value_t = 0.1)]
    test: f64,
    /// Number of cross-validation folds of the training set.
    #[arg(long, default_value_t = 7)]
    folds: usize,
    /// Shuffle seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl SplitArgs {
    fn run(self) -> Outcome {
        let s = split::split(
            &self.dir,
            &SplitOptions {
                test: self.test,
                folds: self.folds,
                seed: self.seed,
            },
        )?;
        let folds: Vec<usize> = s.folds.iter().map(Vec::len).collect();
        println!(
            "{} trajectories: test {} frames ({} trajectories), train {} frames in folds {:?}; lists in {}",
            s.groups,
            s.test.len(),
            s.test_groups,
            s.train.len(),
            folds,
            self.dir.join("splits").display()
        );
        Ok(())
    }
}

/// Auto-labelling method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum LabelMethod {
    /// The paper's: Canny edges, extreme points of line families.
    ExtremeLines,
    /// Ours: contours, polygon fit, sub-pixel line refinement.
    Robust,
}

#[derive(Debug, Args)]
struct LabelArgs {
    /// The dataset folder (labels.csv's images, else DIR/images/*.png).
    dir: PathBuf,
    /// Output labels (labels.csv format); failures go to
    /// label_failures.txt beside it.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Detector method.
    #[arg(long, value_enum, default_value = "extreme-lines")]
    method: LabelMethod,
    /// Print the report as JSON (stdout) instead of a table.
    #[arg(long)]
    json: bool,
    /// Label at most N images (0 = all).
    #[arg(long, default_value_t = 0)]
    limit: usize,
    /// Worker threads; 0: one per core.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl LabelArgs {
    fn run(self) -> Outcome {
        let opts = LabelOptions {
            method: match self.method {
                LabelMethod::ExtremeLines => QuadMethod::ExtremeLines,
                LabelMethod::Robust => QuadMethod::Robust,
            },
            out: self.out.clone(),
            threads: self.threads,
            limit: self.limit,
        };
        let bar = progress_bar(None, self.quiet || self.json, "images");
        let r = label::label(&self.dir, &opts, &|n| bar.inc(n))?;
        bar.finish_and_clear();
        if self.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&r).map_err(anyhow::Error::from)?
            );
            return Ok(());
        }
        println!(
            "{:?}: labelled {} of {} images -> {} ({} failures in {})",
            r.method,
            r.labelled,
            r.images,
            r.out.display(),
            r.failures.len(),
            r.out.with_file_name(label::FAILURES_TXT).display()
        );
        for (f, why) in r.failures.iter().take(10) {
            println!("  not labelled: {f}: {why}");
        }
        match &r.error {
            Some(e) => print!("error against ground truth labels.csv:\n{}", e.table()),
            None => println!("no ground truth (labels.csv) to compare with"),
        }
        if !r.by_condition.is_empty() {
            println!(
                "{:<14} {:>6} {:>11} {:>10} {:>11} {:>9}",
                "condition", "images", "median (px)", "mean (px)", "maxMAE (px)", "<=1px %"
            );
            for (c, e) in &r.by_condition {
                println!(
                    "{:<14} {:>6} {:>11.3} {:>10.3} {:>11.3} {:>9.1}",
                    c,
                    e.n,
                    e.median_px,
                    e.mean_px,
                    e.max_mae_px,
                    100.0 * e.within_1px
                );
            }
        }
        Ok(())
    }
}

#[derive(Debug, Args)]
struct AugmentArgs {
    /// The source dataset folder.
    dir: PathBuf,
    /// Output folder (must not hold a dataset).
    #[arg(long)]
    out: PathBuf,
    /// Worker threads; 0: one per core.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl AugmentArgs {
    fn run(self) -> Outcome {
        let bar = progress_bar(None, self.quiet, "source images");
        let s =
            ibvsd::dataset::augment::augment(&self.dir, &self.out, self.threads, &|n| bar.inc(n))?;
        bar.finish_and_clear();
        println!(
            "{} source images -> {} images in {} ({} labels put in rule order differently from the flip permutation); lists carried over: {}",
            s.sources,
            s.images,
            self.out.display(),
            s.reordered,
            if s.lists.is_empty() {
                "none".to_string()
            } else {
                s.lists.join(" ")
            }
        );
        Ok(())
    }
}
