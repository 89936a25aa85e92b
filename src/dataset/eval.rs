//! `ibvsd eval`: a keypoint detector against labelled images — a dataset
//! folder (optionally one split list) or the frozen seeded test set — with
//! the paper's metric (Fig. 7: mean absolute error of each keypoint
//! coordinate in relative units), the same in pixels, the failures (target
//! not found or detector error) and the median latency. Frames with no tea
//! bag in view (test set v2's `empty` subset) count apart: a detection
//! there is a false positive.
//!
//! Test-set images are rendered first (in parallel) and detected after, one
//! at a time on the calling thread, so the latency is the detector's alone
//! and not shared with the renderer's threads.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::DatasetError;
use super::format::{self, FRAMES_CSV, LABELS_CSV, META_JSON};
use super::metrics::{ErrorAccumulator, ErrorStats};
use crate::camera::Frame;
use crate::detect::KeypointDetector;
use ibvs_sim::render::testset::{self, TestImage};

/// The frozen test set v1, embedded so `--testset v1` works from any folder.
pub const TESTSET_V1_JSON: &str = include_str!("../../sim/testsets/v1.json");
/// The frozen test set v2 (held-out appearance families, renderer v4).
pub const TESTSET_V2_JSON: &str = include_str!("../../sim/testsets/v2.json");

/// What to evaluate on.
#[derive(Debug, Clone, PartialEq)]
pub enum EvalSource {
    /// A dataset folder; `list` restricts it to one split list.
    Dataset {
        /// The folder.
        dir: PathBuf,
        /// A list file (e.g. DIR/splits/test.txt).
        list: Option<PathBuf>,
    },
    /// Seeded test-set images (rendered on the fly).
    TestSet {
        /// Name for the report (`v1` or the file).
        name: String,
        /// The images.
        images: Vec<TestImage>,
    },
}

/// The embedded test set v1.
pub fn testset_v1() -> Result<Vec<TestImage>, DatasetError> {
    embedded("v1", TESTSET_V1_JSON)
}

/// An embedded test set.
fn embedded(name: &str, json: &str) -> Result<Vec<TestImage>, DatasetError> {
    let path = PathBuf::from(format!("<embedded sim/testsets/{name}.json>"));
    let spec: testset::TestSetSpec = serde_json::from_str(json)
        .map_err(|e| DatasetError::parse(&path, e.line(), e.to_string()))?;
    let mut images = spec.images;
    for t in &mut images {
        t.intrinsics = Some(spec.intrinsics);
        t.renderer_version = spec.renderer_version;
    }
    Ok(images)
}

/// `v1`, `v2` (embedded) or a test-set JSON file.
pub fn load_testset(name: &str) -> Result<Vec<TestImage>, DatasetError> {
    match name {
        "v1" => testset_v1(),
        "v2" => embedded("v2", TESTSET_V2_JSON),
        _ => Ok(testset::load(Path::new(name))?),
    }
}

/// Errors of one subset (or of everything).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubsetReport {
    /// Images.
    pub images: usize,
    /// Detector ran, target not found.
    pub not_found: usize,
    /// Detector failed (or image unreadable).
    pub errors: usize,
    /// Corner errors of the detected images.
    pub error: Option<ErrorStats>,
    /// Frames with no tea bag in view (included in `images`).
    pub empty_frames: usize,
    /// Empty frames on which the detector reported a tea bag.
    pub false_positives: usize,
}

impl SubsetReport {
    /// Frames with a tea bag that the detector found (ok, no error), over
    /// all frames with a tea bag; `None` without such frames.
    pub fn success_rate(&self) -> Option<f64> {
        let bag = self.images - self.empty_frames;
        (bag > 0).then(|| (bag - self.not_found - self.errors) as f64 / bag as f64)
    }
}

/// The evaluation result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Detector name.
    pub detector: String,
    /// What it ran on.
    pub source: String,
    /// Image size of the first image [W, H].
    pub size: [u32; 2],
    /// Totals.
    pub total: SubsetReport,
    /// Per subset (test set) or per `condition` (dataset with frames.csv).
    pub subsets: BTreeMap<String, SubsetReport>,
    /// Median detector latency (ms).
    pub latency_ms_median: f64,
    /// 90th percentile latency (ms).
    pub latency_ms_p90: f64,
    /// First few failures: (file or id, reason).
    pub failure_examples: Vec<(String, String)>,
}

/// One image to evaluate.
struct Item {
    id: String,
    subset: Option<String>,
    /// Where the pixels come from.
    image: Pixels,
    /// The corners; `None`: no tea bag in view.
    truth: Option<[[f64; 2]; 4]>,
}

/// An image file (read when its turn comes, so a large dataset is never
/// all in memory) with the size it must have, or rendered pixels.
enum Pixels {
    File(PathBuf, Option<[u32; 2]>),
    Rendered(Result<(u32, u32, Vec<u8>), String>),
}

impl Pixels {
    fn get(self) -> Result<(u32, u32, Vec<u8>), String> {
        match self {
            Pixels::Rendered(r) => r,
            Pixels::File(path, size) => {
                let (w, h, rgb) = format::load_rgb(&path).map_err(|e| e.to_string())?;
                match size {
                    Some(s) if s != [w, h] => Err(DatasetError::ImageSize {
                        path,
                        got_w: w,
                        got_h: h,
                        want_w: s[0],
                        want_h: s[1],
                    }
                    .to_string()),
                    _ => Ok((w, h, rgb)),
                }
            }
        }
    }
}

#[derive(Default)]
struct Acc {
    images: usize,
    not_found: usize,
    errors: usize,
    err: ErrorAccumulator,
    empty_frames: usize,
    false_positives: usize,
}

impl Acc {
    fn report(&self) -> SubsetReport {
        SubsetReport {
            images: self.images,
            not_found: self.not_found,
            errors: self.errors,
            error: self.err.stats(),
            empty_frames: self.empty_frames,
            false_positives: self.false_positives,
        }
    }
}

fn dataset_items(dir: &Path, list: Option<&Path>, limit: usize) -> Result<Vec<Item>, DatasetError> {
    format::require_dir(dir)?;
    let labels = format::read_labels(&dir.join(LABELS_CSV))?;
    let mut rows: Vec<&format::LabelRow> = match list {
        None => labels.iter().collect(),
        Some(l) => {
            let by: std::collections::HashMap<&str, &format::LabelRow> =
                labels.iter().map(|r| (r.file.as_str(), r)).collect();
            format::read_list(l)?
                .iter()
                .map(|f| {
                    by.get(f.as_str())
                        .copied()
                        .ok_or_else(|| DatasetError::Inconsistent {
                            path: l.to_owned(),
                            reason: format!("{f} is not in {}", dir.join(LABELS_CSV).display()),
                        })
                })
                .collect::<Result<_, _>>()?
        }
    };
    if limit > 0 {
        rows.truncate(limit);
    }
    let size = match dir.join(META_JSON) {
        p if p.exists() => Some(format::read_meta(&p)?.size),
        _ => None,
    };
    let condition: std::collections::HashMap<String, String> = match dir.join(FRAMES_CSV) {
        p if p.exists() => {
            let t = format::read_frames(&p)?;
            match t.column("condition") {
                Some(c) => t
                    .rows
                    .iter()
                    .map(|r| (r.file.clone(), r.extra[c].clone()))
                    .collect(),
                None => Default::default(),
            }
        }
        _ => Default::default(),
    };
    Ok(rows
        .into_iter()
        .map(|r| Item {
            id: r.file.clone(),
            subset: condition.get(&r.file).cloned(),
            image: Pixels::File(dir.join(&r.file), size),
            truth: Some(r.corners),
        })
        .collect())
}

fn testset_items(images: &[TestImage], per_subset: usize, threads: usize) -> Vec<Item> {
    let mut picked: Vec<&TestImage> = Vec::new();
    let mut count: BTreeMap<&str, usize> = BTreeMap::new();
    for t in images {
        let c = count.entry(t.subset.as_str()).or_insert(0);
        if per_subset == 0 || *c < per_subset {
            *c += 1;
            picked.push(t);
        }
    }
    let out: Result<Vec<Item>, std::convert::Infallible> = crate::parallel::map_indexed(
        picked.len(),
        threads,
        || Ok(()),
        |_, i| {
            let t = picked[i];
            let k = t
                .intrinsics
                .unwrap_or_else(ibvs_sim::render::Intrinsics::zed_mini_320x180);
            let mut rgb = vec![0u8; 3 * k.width as usize * k.height as usize];
            let (image, truth) = match testset::render_test_image(t, &mut rgb) {
                Ok(gt) => (Ok((k.width, k.height, rgb)), gt.relative(k.width, k.height)),
                Err(e) => (Err(e.to_string()), [[f64::NAN; 2]; 4]),
            };
            Ok(Item {
                id: t.id.clone(),
                subset: Some(t.subset.clone()),
                image: Pixels::Rendered(image),
                truth: (!t.is_empty()).then_some(truth),
            })
        },
    );
    let Ok(items) = out;
    items
}

/// Evaluate `detector` on `source`. `limit`: at most this many images
/// (per subset for a test set; 0 = all). `threads`: for rendering.
pub fn eval(
    detector: &mut dyn KeypointDetector,
    source: &EvalSource,
    limit: usize,
    threads: usize,
) -> Result<EvalReport, DatasetError> {
    let (items, source_name) = match source {
        EvalSource::Dataset { dir, list } => (
            dataset_items(dir, list.as_deref(), limit)?,
            match list {
                Some(l) => format!("{} ({})", dir.display(), l.display()),
                None => dir.display().to_string(),
            },
        ),
        EvalSource::TestSet { name, images } => (
            testset_items(images, limit, threads),
            format!("testset {name}"),
        ),
    };
    let mut total = Acc::default();
    let mut subsets: BTreeMap<String, Acc> = BTreeMap::new();
    let mut latencies = Vec::with_capacity(items.len());
    let mut failure_examples = Vec::new();
    let mut size = [0, 0];
    let mut frame = Frame::default();
    for (seq, item) in items.into_iter().enumerate() {
        let sub = item.subset.clone().map(|s| subsets.entry(s).or_default());
        let mut outcome: Option<[[f64; 2]; 4]> = None;
        let mut fail: Option<(bool, String)> = None;
        match item.image.get() {
            Err(e) => fail = Some((true, e)),
            Ok((w, h, rgb)) => {
                if size == [0, 0] {
                    size = [w, h];
                }
                frame.width = w;
                frame.height = h;
                frame.rgb = rgb;
                frame.seq = seq as u64;
                let t0 = Instant::now();
                let r = detector.detect(&frame);
                latencies.push(t0.elapsed().as_secs_f64() * 1e3);
                match r {
                    Ok(Some(d)) => {
                        outcome = Some(d.corners.map(|[u, v]| [u / f64::from(w), v / f64::from(h)]))
                    }
                    Ok(None) => fail = Some((false, "not found".into())),
                    Err(e) => fail = Some((true, e.to_string())),
                }
            }
        }
        let (w, h) = (frame.width, frame.height);
        let mut accs: Vec<&mut Acc> = vec![&mut total];
        if let Some(s) = sub {
            accs.push(s);
        }
        for a in accs {
            a.images += 1;
            match (&item.truth, &outcome, &fail) {
                (Some(t), Some(p), _) => a.err.add(p, t, w, h),
                (None, Some(_), _) => {
                    a.empty_frames += 1;
                    a.false_positives += 1;
                }
                (None, None, _) => a.empty_frames += 1,
                (_, None, Some((true, _))) => a.errors += 1,
                _ => a.not_found += 1,
            }
        }
        let why = match (&item.truth, &outcome, fail) {
            (None, Some(_), _) => Some("false positive: no tea bag in view".to_owned()),
            (None, None, Some((false, _))) => None,
            (_, _, f) => f.map(|(_, why)| why),
        };
        if let Some(why) = why
            && failure_examples.len() < 20
        {
            failure_examples.push((item.id, why));
        }
    }
    latencies.sort_by(f64::total_cmp);
    let q = |p: f64| {
        if latencies.is_empty() {
            f64::NAN
        } else {
            latencies[(((latencies.len() - 1) as f64) * p).round() as usize]
        }
    };
    Ok(EvalReport {
        detector: detector.name().to_string(),
        source: source_name,
        size,
        total: total.report(),
        subsets: subsets
            .iter()
            .map(|(k, a)| (k.clone(), a.report()))
            .collect(),
        latency_ms_median: q(0.5),
        latency_ms_p90: q(0.9),
        failure_examples,
    })
}

impl EvalReport {
    /// The human-readable table.
    pub fn table(&self) -> String {
        let t = &self.total;
        let mut s = format!(
            "detector {} on {}: {} images ({}x{}), {} not found, {} errors; latency median {:.2} ms, p90 {:.2} ms\n",
            self.detector,
            self.source,
            t.images,
            self.size[0],
            self.size[1],
            t.not_found,
            t.errors,
            self.latency_ms_median,
            self.latency_ms_p90
        );
        if t.empty_frames > 0 {
            s.push_str(&format!(
                "frames without a tea bag: {}, false positives {} ({:.1} %); frames with one found: {:.1} %\n",
                t.empty_frames,
                t.false_positives,
                100.0 * t.false_positives as f64 / t.empty_frames as f64,
                100.0 * t.success_rate().unwrap_or(f64::NAN)
            ));
        }
        match &t.error {
            Some(e) => s.push_str(&e.table()),
            None => s.push_str("no image detected: no error statistics\n"),
        }
        if !self.subsets.is_empty() {
            s.push_str(&format!(
                "{:<14} {:>6} {:>6} {:>6} {:>6} {:>10} {:>11} {:>10} {:>9}\n",
                "subset",
                "images",
                "fail",
                "errors",
                "FP",
                "mean (px)",
                "maxMAE (px)",
                "max (px)",
                "<=1px %"
            ));
            for (name, r) in &self.subsets {
                let (mean, mmae, max, w1) = r
                    .error
                    .as_ref()
                    .map_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN), |e| {
                        (e.mean_px, e.max_mae_px, e.max_px, 100.0 * e.within_1px)
                    });
                s.push_str(&format!(
                    "{:<14} {:>6} {:>6} {:>6} {:>6} {:>10.3} {:>11.3} {:>10.3} {:>9.1}\n",
                    name, r.images, r.not_found, r.errors, r.false_positives, mean, mmae, max, w1
                ));
            }
        }
        s
    }
}
