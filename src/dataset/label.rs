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
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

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
    if truth.is_some() && out.file_name() == Some(std::ffi::OsStr::new(LABELS_CSV)) {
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
    }
    // Build one detector now so bad parameters fail before any work.
    QuadDetector::new(QuadConfig::with_method(opts.method))?;
    let n = files.len();
    let threads = match opts.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        t => t,
    }
    .clamp(1, n.max(1));
    type Outcome = Result<([[f64; 2]; 4], u32, u32), String>;
    let results: Mutex<Vec<Option<Outcome>>> = Mutex::new(vec![None; n]);
    let next = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                let Ok(mut det) = QuadDetector::new(QuadConfig::with_method(opts.method)) else {
                    return;
                };
                let mut frame = Frame::default();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        return;
                    }
                    let outcome = match format::load_rgb(&dir.join(&files[i])) {
                        Err(e) => Err(e.to_string()),
                        Ok((w, h, rgb)) => {
                            frame.width = w;
                            frame.height = h;
                            frame.rgb = rgb;
                            match det.detect(&frame) {
                                Ok(Some(d)) => Ok((
                                    d.corners.map(|[u, v]| [u / f64::from(w), v / f64::from(h)]),
                                    w,
                                    h,
                                )),
                                Ok(None) => Err("no quadrilateral found".into()),
                                Err(e) => Err(e.to_string()),
                            }
                        }
                    };
                    results.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(outcome);
                    progress(1);
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    let truth_of: std::collections::HashMap<&str, &LabelRow> = truth
        .iter()
        .flatten()
        .map(|r| (r.file.as_str(), r))
        .collect();
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    let condition_of: std::collections::HashMap<String, String> = match dir.join(FRAMES_CSV) {
        p if p.exists() && truth.is_some() => {
            let t = format::read_frames(&p)?;
            match t.column("condition") {
                Some(c) => t
                    .rows
                    .into_iter()
                    .map(|r| (r.file, r.extra[c].clone()))
                    .collect(),
                None => Default::default(),
            }
        }
        _ => Default::default(),
    };
    let mut acc = ErrorAccumulator::default();
    let mut by: BTreeMap<String, ErrorAccumulator> = BTreeMap::new();
    for (file, r) in files.iter().zip(results) {
        match r.unwrap_or_else(|| Err("not processed (worker failed)".into())) {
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
