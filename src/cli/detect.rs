//! `ibvsd detect`: run a keypoint detector on image files and print one JSON
//! object per image. A bad image (missing, empty, truncated, wrong size)
//! gets an error line of its own; the other images are still processed.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::{Args, ValueEnum};
use ibvsd::camera::Frame;
use ibvsd::config::Config;
use ibvsd::detect::KeypointDetector;
use ibvsd::detect::apriltag::{AprilTagConfig, AprilTagDetector};
use ibvsd::detect::onnx::{OnnxConfig, OnnxDetector};
use ibvsd::detect::quad::{QuadConfig, QuadDetector, QuadMethod};

use crate::{Failure, Outcome};

/// Which detector to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DetectorChoice {
    /// Contours + polygon fit + sub-pixel line refinement.
    Quad,
    /// The paper's auto-labeller (Canny, extreme lines).
    QuadExtreme,
    /// Centres of four tag36h11 tags (ids 0-3).
    Apriltag,
    /// The ONNX keypoint model (`--model`, or `detector.model` of `--config`).
    Onnx,
}

#[derive(Debug, Args)]
pub struct DetectArgs {
    /// Detector to run.
    #[arg(long, value_enum, default_value = "quad")]
    detector: DetectorChoice,
    /// ONNX model file (detector onnx).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Config file for detector settings (ONNX Runtime library, threads).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Images (PNG or JPEG).
    #[arg(required = true)]
    images: Vec<PathBuf>,
}

impl DetectArgs {
    pub fn run(self) -> Outcome {
        let config = match &self.config {
            Some(p) => Config::load(p)?,
            None => Config::embedded_sim()?,
        };
        let mut detector: Box<dyn KeypointDetector> = match self.detector {
            DetectorChoice::Quad => Box::new(QuadDetector::new(QuadConfig::default())?),
            DetectorChoice::QuadExtreme => Box::new(QuadDetector::new(QuadConfig::with_method(
                QuadMethod::ExtremeLines,
            ))?),
            DetectorChoice::Apriltag => Box::new(AprilTagDetector::new(AprilTagConfig::default())?),
            DetectorChoice::Onnx => {
                let mut dc = config.detector.clone();
                if let Some(m) = &self.model {
                    dc.model = Some(m.clone());
                }
                let oc = OnnxConfig::from_detector_config(&dc)?;
                Box::new(OnnxDetector::load(&oc)?)
            }
        };
        let mut frame = Frame::default();
        let mut failures = 0usize;
        for path in &self.images {
            let line = match load_frame(path, &mut frame) {
                Err(e) => {
                    failures += 1;
                    error_line(path, &format!("{e:#}"))
                }
                Ok(()) => {
                    let t0 = Instant::now();
                    let result = detector.detect(&frame);
                    let ms = t0.elapsed().as_secs_f64() * 1e3;
                    match result {
                        Ok(Some(d)) => serde_json::json!({
                            "image": path, "ok": true, "corners": d.corners,
                            "scores": d.scores, "ms": ms,
                        }),
                        Ok(None) => serde_json::json!({
                            "image": path, "ok": false, "corners": null, "ms": ms,
                        }),
                        Err(e) => {
                            failures += 1;
                            error_line(path, &e.to_string())
                        }
                    }
                }
            };
            println!("{line}");
        }
        if failures > 0 {
            return Err(Failure::Runtime(anyhow::anyhow!(
                "{failures} of {} images could not be processed",
                self.images.len()
            )));
        }
        Ok(())
    }
}

fn error_line(path: &Path, error: &str) -> serde_json::Value {
    serde_json::json!({ "image": path, "ok": false, "corners": null, "error": error })
}

/// Decode an image file into `frame` (RGB8).
fn load_frame(path: &Path, frame: &mut Frame) -> anyhow::Result<()> {
    let img = image::ImageReader::open(path)
        .with_context(|| format!("{}: cannot open", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("{}: cannot read", path.display()))?
        .decode()
        .with_context(|| format!("{}: cannot decode", path.display()))?
        .into_rgb8();
    if img.width() == 0 || img.height() == 0 {
        anyhow::bail!("{}: empty image", path.display());
    }
    frame.reshape(img.width(), img.height());
    frame.rgb.copy_from_slice(img.as_raw());
    Ok(())
}

impl From<ibvsd::detect::DetectError> for Failure {
    fn from(e: ibvsd::detect::DetectError) -> Self {
        Failure::Runtime(e.into())
    }
}
