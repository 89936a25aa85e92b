//! Quad detectors on the renderer's frozen test set (sim/testsets/v1.json):
//! success rate and per-corner error per subset for both methods, printed
//! as a table, and the acceptance bar on the clean subset.
//!
//! Table over all subsets (prints; ~420 renders):
//! `cargo test --release --test detect_testset -- --ignored --nocapture`
//! Set `DETECT_DUMP=/some/dir` to write PNGs of the misses there.

use ibvs_sim::render::testset::{self, SUBSETS, TestImage};
use ibvsd::camera::Frame;
use ibvsd::detect::KeypointDetector;
use ibvsd::detect::quad::{QuadConfig, QuadDetector, QuadMethod};

/// A detection within this max corner error (px) counts as a success.
const HIT_PX: f64 = 1.0;

fn images() -> Vec<TestImage> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sim/testsets/v1.json");
    testset::load(&p).expect("load sim/testsets/v1.json")
}

#[derive(Debug, Default, Clone)]
struct Stats {
    n: usize,
    found: usize,
    hits: usize,
    /// Per-corner errors of found detections.
    errs: Vec<f64>,
}

impl Stats {
    fn add(&mut self, err: Option<[f64; 4]>) {
        self.n += 1;
        if let Some(e) = err {
            self.found += 1;
            if e.iter().all(|&x| x <= HIT_PX) {
                self.hits += 1;
            }
            self.errs.extend(e);
        }
    }

    fn row(&self) -> String {
        let mut e = self.errs.clone();
        e.sort_by(f64::total_cmp);
        let q = |p: f64| {
            if e.is_empty() {
                f64::NAN
            } else {
                e[((e.len() - 1) as f64 * p).round() as usize]
            }
        };
        format!(
            "{:>4} {:>6.1}% {:>6.1}% {:>7.3} {:>7.3} {:>8.2}",
            self.n,
            100.0 * self.found as f64 / self.n as f64,
            100.0 * self.hits as f64 / self.n as f64,
            q(0.5),
            q(0.95),
            q(1.0)
        )
    }
}

/// Run both methods on the given images; per (method, subset) stats.
fn evaluate(imgs: &[&TestImage]) -> Vec<(QuadMethod, String, Stats)> {
    let dump = std::env::var_os("DETECT_DUMP").map(std::path::PathBuf::from);
    let methods = [QuadMethod::Robust, QuadMethod::ExtremeLines];
    let mut dets: Vec<QuadDetector> = methods
        .iter()
        .map(|&m| QuadDetector::new(QuadConfig::with_method(m)).unwrap())
        .collect();
    let mut out: Vec<(QuadMethod, String, Stats)> = Vec::new();
    for m in methods {
        for s in SUBSETS {
            out.push((m, s.to_string(), Stats::default()));
        }
    }
    let mut frame = Frame::default();
    for t in imgs {
        let k = t.intrinsics.unwrap();
        frame.reshape(k.width, k.height);
        let gt = testset::render_test_image(t, &mut frame.rgb)
            .unwrap_or_else(|e| panic!("{}: {e}", t.id));
        for (m, det) in methods.iter().zip(dets.iter_mut()) {
            let d = det
                .detect(&frame)
                .unwrap_or_else(|e| panic!("{}: {e}", t.id));
            let err = d.map(|d| {
                std::array::from_fn(|i| {
                    let (a, b) = (d.corners[i], gt.corners[i]);
                    (a[0] - b[0]).hypot(a[1] - b[1])
                })
            });
            let miss = err.is_none_or(|e: [f64; 4]| e.iter().any(|&x| x > HIT_PX));
            if let (Some(dir), true, QuadMethod::Robust) = (&dump, miss, m) {
                let _ = std::fs::create_dir_all(dir);
                let img = image::RgbImage::from_raw(k.width, k.height, frame.rgb.clone()).unwrap();
                let _ = img.save(dir.join(format!("{}.png", t.id)));
                // And a 4x close-up of the bag.
                let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, 0.0f64, 0.0f64);
                for c in gt.corners {
                    (x0, y0, x1, y1) = (x0.min(c[0]), y0.min(c[1]), x1.max(c[0]), y1.max(c[1]));
                }
                let x0 = (x0 - 10.0).max(0.0) as u32;
                let y0 = (y0 - 10.0).max(0.0) as u32;
                let cw = ((x1 + 10.0) as u32).min(k.width) - x0;
                let ch = ((y1 + 10.0) as u32).min(k.height) - y0;
                let crop = image::imageops::crop_imm(&img, x0, y0, cw, ch).to_image();
                let big = image::imageops::resize(
                    &crop,
                    4 * cw,
                    4 * ch,
                    image::imageops::FilterType::Nearest,
                );
                let _ = big.save(dir.join(format!("{}-x4-at-{x0}-{y0}.png", t.id)));
                println!(
                    "miss {}: err {err:?}\n  got {:?}\n  gt  {:?}",
                    t.id,
                    d.map(|d| d.corners),
                    gt.corners
                );
            }
            out.iter_mut()
                .find(|(mm, s, _)| mm == m && *s == t.subset)
                .unwrap()
                .2
                .add(err);
        }
    }
    out
}

fn print_table(rows: &[(QuadMethod, String, Stats)]) {
    println!("method         subset           n  found  <=1px  med_px  p95_px   max_px");
    for (m, s, st) in rows {
        if st.n > 0 {
            println!("{:<14} {:<14} {}", format!("{m:?}"), s, st.row());
        }
    }
}

fn clean_hit_rate() -> (usize, usize) {
    let all = images();
    let only = std::env::var("DETECT_ONLY").ok();
    let clean: Vec<&TestImage> = all
        .iter()
        .filter(|t| t.subset == "clean" && only.as_ref().is_none_or(|o| *o == t.id))
        .collect();
    let rows = evaluate(&clean);
    print_table(&rows);
    let st = &rows
        .iter()
        .find(|(m, s, _)| *m == QuadMethod::Robust && s == "clean")
        .unwrap()
        .2;
    (st.hits, st.n)
}

/// The acceptance bar (measured with renderer v3: 68/70 = 97.1 %;
/// the misses are white bags on white speckled tables whose outline is
/// barely visible in luma).
#[test]
fn robust_finds_95_percent_of_clean_within_1px() {
    let (hits, n) = clean_hit_rate();
    assert!(n >= 60 || std::env::var_os("DETECT_ONLY").is_some());
    assert!(
        hits as f64 >= 0.95 * n as f64,
        "robust: {hits}/{n} clean images within {HIT_PX} px"
    );
}

#[test]
#[ignore = "report: renders all ~420 images; run with --release --ignored --nocapture"]
fn table_all_subsets() {
    let all = images();
    let refs: Vec<&TestImage> = all.iter().collect();
    print_table(&evaluate(&refs));
}
