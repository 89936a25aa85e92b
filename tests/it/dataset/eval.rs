//! `ibvsd eval`: the ONNX detector (the tiny test model) and a classical
//! one over a generated dataset and over part of the frozen test set; the
//! table, the JSON summary and the bad-input errors.

use crate::common::dataset::{dataset, tmp};
use ibvsd::dataset::eval::{EvalSource, eval, testset_v1};
use ibvsd::dataset::split::{SplitOptions, split};
use ibvsd::detect::onnx::OnnxDetector;
use ibvsd::detect::quad::{QuadConfig, QuadDetector};

fn ibvsd_ort(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(args)
        .env("ORT_DYLIB_PATH", crate::common::onnx::library())
        .output()
        .unwrap()
}

/// `ibvsd eval --detector quad --dataset DIR EXTRA…`.
fn eval_quad(dir: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["eval", "--detector", "quad", "--dataset", dir];
    args.extend_from_slice(extra);
    ibvsd_ort(&args)
}

#[test]
fn onnx_model_on_dataset_and_testset() {
    let d = dataset("eval-ds", 8, 2, 4);
    let mut det = OnnxDetector::load(&crate::common::onnx::config("kp_valid")).unwrap();
    let r = eval(
        &mut det,
        &EvalSource::Dataset {
            dir: d.clone(),
            list: None,
        },
        0,
        1,
    )
    .unwrap();
    eprintln!("{}", r.table());
    assert_eq!(r.detector, "onnx");
    assert_eq!(r.total.images, 8);
    let detected = r.total.error.as_ref().map_or(0, |e| e.n);
    assert_eq!(detected + r.total.not_found + r.total.errors, 8);
    assert_eq!(r.total.errors, 0);
    assert!(r.latency_ms_median.is_finite() && r.latency_ms_median > 0.0);
    assert!(!r.subsets.is_empty(), "per-condition rows from frames.csv");

    // One image per subset of the frozen test set.
    let images = testset_v1().unwrap();
    assert_eq!(images.len(), 420);
    let r = eval(
        &mut det,
        &EvalSource::TestSet {
            name: "v1".into(),
            images,
        },
        1,
        2,
    )
    .unwrap();
    eprintln!("{}", r.table());
    assert_eq!(r.total.images, 6);
    assert_eq!(r.subsets.len(), 6);
    assert_eq!(r.size, [320, 180]);
    assert!(r.subsets.values().all(|s| s.images == 1));

    // A classical detector gets the same table, here on a split list.
    split(
        &d,
        &SplitOptions {
            test: 0.25,
            folds: 2,
            seed: 1,
        },
    )
    .unwrap();
    let mut q = QuadDetector::new(QuadConfig::default()).unwrap();
    let list = d.join("splits/test.txt");
    let r = eval(
        &mut q,
        &EvalSource::Dataset {
            dir: d.clone(),
            list: Some(list),
        },
        0,
        1,
    )
    .unwrap();
    assert_eq!(r.total.images, 2);
    assert_eq!(r.detector, "quad-robust");
    let detected = r.total.error.as_ref().map_or(0, |e| e.n);
    assert_eq!(detected + r.total.not_found + r.total.errors, 2);
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn cli_table_json_and_bad_input() {
    let d = dataset("eval-cli", 4, 2, 9);
    let json = d.join("eval.json");
    let model = crate::common::onnx::model("kp_valid");
    let out = ibvsd_ort(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--dataset",
        d.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("detector onnx") && stdout.contains("latency median"),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["total"]["images"], 4);
    // quad on one test-set image per subset.
    let out = ibvsd_ort(&[
        "eval",
        "--detector",
        "quad",
        "--testset",
        "v1",
        "--limit",
        "1",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for s in ibvs_sim::render::testset::SUBSETS {
        assert!(stdout.contains(s), "{s} row missing:\n{stdout}");
    }
    assert!(stdout.contains("x1") && stdout.contains("y4"), "{stdout}");
    // Missing folder.
    let out = eval_quad("/nonexistent/eval", &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/eval"));
    // Malformed labels.csv line.
    let bad = tmp("eval-bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(
        bad.join("labels.csv"),
        "file,x1,y1,x2,y2,x3,y3,x4,y4\nimages/00000.png,0.1,0.2,0.3,0.4,0.5,0.6,0.7,nan\n",
    )
    .unwrap();
    let out = eval_quad(bad.to_str().unwrap(), &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(err.contains("labels.csv:2:") && err.contains("y4"), "{err}");
    // A wrong-size image counts as an error row with the reason.
    ibvsd::dataset::format::save_png(&d.join("images/00001.png"), 32, 18, &[0u8; 32 * 18 * 3])
        .unwrap();
    let out = eval_quad(d.to_str().unwrap(), &["--json", json.to_str().unwrap()]);
    assert!(out.status.success());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["total"]["errors"], 1);
    let why = v["failure_examples"][0][1].as_str().unwrap();
    assert!(why.contains("32x18") && why.contains("320x180"), "{why}");
    // Neither --dataset nor --testset: usage error.
    let out = ibvsd_ort(&["eval", "--detector", "quad"]);
    assert_eq!(out.status.code(), Some(2));
    for x in [d, bad] {
        let _ = std::fs::remove_dir_all(x);
    }
}

/// Says "found" (a fixed quad) or "not found" on every frame.
struct Always(bool);

impl ibvsd::detect::KeypointDetector for Always {
    fn detect(
        &mut self,
        _: &ibvsd::camera::Frame,
    ) -> Result<Option<ibvsd::detect::Detection>, ibvsd::detect::DetectError> {
        Ok(self.0.then_some(ibvsd::detect::Detection {
            corners: [[100.0, 50.0], [220.0, 50.0], [220.0, 130.0], [100.0, 130.0]],
            scores: [1.0; 4],
        }))
    }
    fn name(&self) -> &str {
        "always"
    }
}

#[test]
fn frames_without_a_tea_bag_count_false_positives() {
    use ibvsd::dataset::eval::load_testset;
    // Two frames of each v2 subset: 8 with a tea bag, 2 without.
    let images = load_testset("v2").unwrap();
    let source = EvalSource::TestSet {
        name: "v2".into(),
        images,
    };
    let yes = eval(&mut Always(true), &source, 2, 2).unwrap();
    eprintln!("{}", yes.table());
    assert_eq!((yes.total.images, yes.total.empty_frames), (10, 2));
    assert_eq!(yes.total.false_positives, 2);
    assert_eq!(yes.total.success_rate(), Some(1.0));
    assert_eq!(
        yes.total.error.as_ref().unwrap().n,
        8,
        "errors over the bag frames only"
    );
    assert_eq!(yes.subsets["empty"].false_positives, 2);
    assert!(
        yes.table().contains("false positives 2 (100.0 %)"),
        "{}",
        yes.table()
    );
    assert!(
        yes.failure_examples
            .iter()
            .any(|(_, why)| why.contains("false positive"))
    );
    let no = eval(&mut Always(false), &source, 2, 2).unwrap();
    assert_eq!((no.total.false_positives, no.total.not_found), (0, 8));
    assert_eq!(no.total.success_rate(), Some(0.0));
    // A correct "not found" on an empty frame is no failure.
    assert!(
        no.failure_examples
            .iter()
            .all(|(id, _)| !id.starts_with("empty"))
    );
}
