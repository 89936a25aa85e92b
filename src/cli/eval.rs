//! `ibvsd eval`: a keypoint detector (the ONNX model by default, or a
//! classical one) against a labelled dataset or the frozen test set; prints
//! the paper's per-coordinate MAE table and writes a JSON summary.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use ibvsd::config::Config;
use ibvsd::dataset::eval::{self, EvalSource};
use ibvsd::detect::KeypointDetector;
use ibvsd::detect::apriltag::{AprilTagConfig, AprilTagDetector};
use ibvsd::detect::onnx::{OnnxConfig, OnnxDetector};
use ibvsd::detect::quad::{QuadConfig, QuadDetector, QuadMethod};

use crate::{Failure, Outcome};

/// Which detector to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum EvalDetector {
    /// The ONNX keypoint model (`--model`).
    Onnx,
    /// Contours + polygon fit + sub-pixel lines.
    Quad,
    /// The paper's auto-labeller (Canny, extreme lines).
    QuadExtreme,
    /// AprilTag centres (only meaningful on tag scenes).
    Apriltag,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Detector.
    #[arg(long, value_enum, default_value = "onnx")]
    detector: EvalDetector,
    /// ONNX model file (detector onnx).
    #[arg(long)]
    model: Option<PathBuf>,
    /// A dataset folder (labels.csv + images).
    #[arg(long, conflicts_with = "testset", required_unless_present = "testset")]
    dataset: Option<PathBuf>,
    /// Only the files of this list (e.g. DIR/splits/test.txt).
    #[arg(long, requires = "dataset")]
    list: Option<PathBuf>,
    /// The frozen seeded test set: `v1` (embedded, 420 images rendered at
    /// 320x180, 6 subsets) or a test-set JSON file.
    #[arg(long)]
    testset: Option<String>,
    /// At most N images (per subset with --testset); 0 = all.
    #[arg(long, default_value_t = 0)]
    limit: usize,
    /// Write the summary as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// ONNX Runtime intra-op threads (0: its default); also the test set's
    /// render threads.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Config for detector settings (ONNX Runtime library); default embedded.
    #[arg(long)]
    config: Option<PathBuf>,
}

impl EvalArgs {
    pub fn run(self) -> Outcome {
        let config = match &self.config {
            Some(p) => Config::load(p)?,
            None => Config::embedded_sim()?,
        };
        let mut detector: Box<dyn KeypointDetector> = match self.detector {
            EvalDetector::Onnx => {
                let mut dc = config.detector.clone();
                if let Some(m) = &self.model {
                    dc.model = Some(m.clone());
                }
                let mut oc = OnnxConfig::from_detector_config(&dc)?;
                if self.threads > 0 {
                    oc.threads = self.threads;
                }
                Box::new(OnnxDetector::load(&oc)?)
            }
            EvalDetector::Quad => Box::new(QuadDetector::new(QuadConfig::default())?),
            EvalDetector::QuadExtreme => Box::new(QuadDetector::new(QuadConfig::with_method(
                QuadMethod::ExtremeLines,
            ))?),
            EvalDetector::Apriltag => Box::new(AprilTagDetector::new(AprilTagConfig::default())?),
        };
        let source = match (&self.dataset, &self.testset) {
            (Some(dir), _) => EvalSource::Dataset {
                dir: dir.clone(),
                list: self.list.clone(),
            },
            (None, Some(name)) => EvalSource::TestSet {
                name: name.clone(),
                images: eval::load_testset(name)?,
            },
            (None, None) => {
                eprintln!("error: give --dataset DIR or --testset v1");
                return Err(Failure::Usage);
            }
        };
        let report = eval::eval(detector.as_mut(), &source, self.limit, self.threads)?;
        print!("{}", report.table());
        if let Some(path) = &self.json {
            crate::cli::dataset::write_json(path, &report)?;
        }
        Ok(())
    }
}
