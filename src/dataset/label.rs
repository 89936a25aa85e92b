//! `ibvsd dataset label`: the paper's automatic annotation. Each image goes
//! through the Canny quadrilateral detector of `detect::quad`
//! (`extreme-lines` is the paper's method: extreme edge points of line
//! families; `robust` is ours: contours and sub-pixel line fits), and the
//! corners it finds become a labels.csv-format file. Images it cannot label
//! are listed in `label_failures.txt` next to it (`file<TAB>reason`), for a
//! person to label or drop. When the dataset has ground truth (labels.csv,
//! e.g. from `generate`), the labeller's own error against it is reported:
//! that is how far the paper's labels can be trusted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::DatasetError;
use super::format::{self, FRAMES_CSV, IMAGES_DIR, LABELS_CSV, LabelRow};
use super::metrics::{ErrorAccumulator, ErrorStats};
use crate::camera::Frame;
use crate::detect::KeypointDetector;
use crate::detect::quad::{QuadConfig, QuadDetector, QuadMethod};

/// Name of the failure list written next to the output.
pub const FAILURES_TXT: &str = "label_failures.txt";

/// What to label and how.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelOptions {
    /// Detector method.
    pub method: QuadMethod,
    /// Output file; default `DIR/labels_auto.csv`.
    pub out: Option<PathBuf>,
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// Label at most this many images (0: all).
    pub limit: usize,
}

impl Default for LabelOptions {
    fn default() -> Self {
        Self {
            method: QuadMethod::ExtremeLines,
            out: None,
            threads: 0,
            limit: 0,
        }
    }
}

/// What `label` did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelReport {
    /// Method used (`extreme_lines` or `robust`).
    pub method: QuadMethod,
    /// Images tried.
    pub images: usize,
    /// Images labelled.
    pub labelled: usize,
    /// Images not labelled, with the reason.
    pub failures: Vec<(String, String)>,
    /// The output file.
    pub out: PathBuf,
    /// Error against ground truth labels.csv (labelled images only), when
    /// the dataset has it.
    pub error: Option<ErrorStats>,
    /// The same per frames.csv `condition` (when the dataset has one).
    pub by_condition: BTreeMap<String, ErrorStats>,
}

/// The images of a dataset: labels.csv's files (with their labels) if it
/// exists, else every `*.png` in `DIR/images`, sorted.
fn images_of(dir: &Path) -> Result<(Vec<String>, Option<Vec<LabelRow>>), DatasetError> {
    let labels_path = dir.join(LABELS_CSV);
    if labels_path.exists() {
        let rows = format::read_labels(&labels_path)?;
        return Ok((rows.iter().map(|r| r.file.clone()).collect(), Some(rows)));
    }
    let images = dir.join(IMAGES_DIR);
    let entries = std::fs::read_dir(&images).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            DatasetError::Missing {
                path: images.clone(),
                what: "images folder (and no labels.csv)",
            }
        } else {
            DatasetError::io(&images, e)
        }
    })?;
    let mut files: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".png"))
        .map(|n| format!("{IMAGES_DIR}/{n}"))
        .collect();
    files.sort();
    Ok((files, None))
}

/// Refuse an `--out` that would overwrite the ground truth of `dir`.
fn check_out(dir: &Path, out: &Path, has_truth: bool) -> Result<(), DatasetError> {
    if !has_truth || out.file_name() != Some(std::ffi::OsStr::new(LABELS_CSV)) {
        return Ok(());
    }
    let same = match (
        out.parent().map(std::fs::canonicalize),
        std::fs::canonicalize(dir),
    ) {
        (Some(Ok(a)), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(DatasetError::Argument {
            arg: "--out",
            reason: format!(
                "{} holds the ground truth; write the automatic labels elsewhere",
                out.display()
            ),
        });
    }
    Ok(())
}

/// One image's outcome: relative corners and the image size, or why it
/// got no label.
type Outcome = Result<([[f64; 2]; 4], u32, u32), String>;

/// Label one image with `det`, reusing `frame`'s buffer.
fn label_one(det: &mut QuadDetector, frame: &mut Frame, path: &Path) -> Outcome {
    let (w, h, rgb) = format::load_rgb(path).map_err(|e| e.to_string())?;
    frame.width = w;
    frame.height = h;
    frame.rgb = rgb;
    match det.detect(frame) {
        Ok(Some(d)) => Ok((
            d.corners.map(|[u, v]| [u / f64::from(w), v / f64::from(h)]),
            w,
            h,
        )),
        Ok(None) => Err("no quadrilateral found".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// The `condition` column of frames.csv by file, where the set has truth
/// and that column (the error is tabled per condition).
fn conditions_of(
    dir: &Path,
    has_truth: bool,
) -> Result<std::collections::HashMap<String, String>, DatasetError> {
    let p = dir.join(FRAMES_CSV);
    if !(has_truth && p.exists()) {
        return Ok(Default::default());
    }
    let t = format::read_frames(&p)?;
    Ok(match t.column("condition") {
        Some(c) => t
            .rows
            .into_iter()
            .map(|r| (r.file, r.extra[c].clone()))
            .collect(),
        None => Default::default(),
    })
}

/// Label the images of `dir`.
pub fn label(
    dir: &Path,
    opts: &LabelOptions,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<LabelReport, DatasetError> {
    format::require_dir(dir)?;
    let (mut files, truth) = images_of(dir)?;
    if opts.limit > 0 {
        files.truncate(opts.limit);
    }
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| dir.join("labels_auto.csv"));
    check_out(dir, &out, truth.is_some())?;
    // Build one detector now so bad parameters fail before any work.
    QuadDetector::new(QuadConfig::with_method(opts.method))?;
    let n = files.len();
    let results = crate::parallel::map_indexed(
        n,
        opts.threads,
        || -> Result<_, DatasetError> {
            Ok((
                QuadDetector::new(QuadConfig::with_method(opts.method))?,
                Frame::default(),
            ))
        },
        |(det, frame), i| {
            let outcome = label_one(det, frame, &dir.join(&files[i]));
            progress(1);
            Ok(outcome)
        },
    )?;
    let truth_of: std::collections::HashMap<&str, &LabelRow> = truth
        .iter()
        .flatten()
        .map(|r| (r.file.as_str(), r))
        .collect();
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    let condition_of = conditions_of(dir, truth.is_some())?;
    let mut acc = ErrorAccumulator::default();
    let mut by: BTreeMap<String, ErrorAccumulator> = BTreeMap::new();
    for (file, r) in files.iter().zip(results) {
        match r {
            Ok((corners, w, h)) => {
                if let Some(t) = truth_of.get(file.as_str()) {
                    acc.add(&corners, &t.corners, w, h);
                    if let Some(c) = condition_of.get(file) {
                        by.entry(c.clone())
                            .or_default()
                            .add(&corners, &t.corners, w, h);
                    }
                }
                rows.push(LabelRow {
                    file: file.clone(),
                    corners,
                });
            }
            Err(reason) => failures.push((file.clone(), reason)),
        }
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| DatasetError::io(parent, e))?;
    }
    format::write_labels(&out, &rows)?;
    let fail_path = out.with_file_name(FAILURES_TXT);
    let mut text = String::new();
    for (f, why) in &failures {
        text.push_str(&format!("{f}\t{why}\n"));
    }
    format::write_atomic(&fail_path, text.as_bytes())?;
    Ok(LabelReport {
        method: opts.method,
        images: n,
        labelled: rows.len(),
        failures,
        out,
        error: acc.stats(),
        by_condition: by
            .iter()
            .filter_map(|(k, a)| a.stats().map(|s| (k.clone(), s)))
            .collect(),
    })
}
