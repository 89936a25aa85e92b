//! A model trained and exported by `train/` (python -m train export) runs in
//! the daemon's ONNX detector and gives the same outputs as PyTorch did on
//! the same 8-bit image, to 1e-4 (relative coordinates and scores).
//!
//! The export writes `PREFIX.png` (the input) and `PREFIX.json` (torch's
//! outputs). By default this checks the shipped model
//! (`models/keypoints-rt.onnx` with `models/keypoints-rt.reference.*`);
//! `scripts/test-train` trains a fresh model for a few steps and points
//! `IBVSD_TRAINED_MODEL` / `IBVSD_TRAINED_REFERENCE` at it.

use std::path::PathBuf;

use ibvsd::camera::Frame;
use ibvsd::detect::onnx::{Layout, OnnxConfig, OnnxDetector};

const TOL: f32 = 1e-4;

fn paths() -> (PathBuf, PathBuf) {
    let root = crate::common::onnx::root();
    let model = std::env::var_os("IBVSD_TRAINED_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("models/keypoints-rt.onnx"));
    let reference = std::env::var_os("IBVSD_TRAINED_REFERENCE")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("models/keypoints-rt.reference"));
    (model, reference)
}

fn floats(v: &serde_json::Value, key: &str, n: usize) -> Option<Vec<f32>> {
    let a = v.get(key)?.as_array()?;
    assert_eq!(a.len(), n, "{key}: {} values, expected {n}", a.len());
    Some(
        a.iter()
            .map(|x| x.as_f64().expect("number") as f32)
            .collect(),
    )
}

#[test]
fn trained_model_matches_torch_in_the_rust_detector() {
    let (model, reference) = paths();
    // PREFIX.json / PREFIX.png (the prefix may itself contain a dot).
    let with_suffix = |ext: &str| {
        let mut p = reference.clone().into_os_string();
        p.push(ext);
        PathBuf::from(p)
    };
    let json_path = with_suffix(".json");
    let png_path = with_suffix(".png");
    let text = std::fs::read_to_string(&json_path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (run python -m train export --reference)",
            json_path.display()
        )
    });
    let refv: serde_json::Value = serde_json::from_str(&text).expect("reference JSON");
    let img = image::open(&png_path)
        .unwrap_or_else(|e| panic!("{}: {e}", png_path.display()))
        .to_rgb8();
    let (w, h) = img.dimensions();
    assert_eq!((w, h), (320, 180), "reference image size");
    let frame = Frame {
        width: w,
        height: h,
        rgb: img.into_raw(),
        stamp: std::time::Duration::ZERO,
        seq: 0,
    };

    let mut det = OnnxDetector::load(&OnnxConfig {
        model: model.clone(),
        library: Some(crate::common::onnx::library()),
        threads: 2,
        use_cuda: false,
    })
    .unwrap_or_else(|e| panic!("{}: {e}", model.display()));
    let c = det.contract().clone();
    assert_eq!(c.layout, Layout::Nchw);
    assert_eq!((c.height, c.width), (180, 320));
    assert!(
        c.defaulted.is_empty(),
        "metadata keys defaulted: {:?}",
        c.defaulted
    );

    let torch_corners = floats(&refv, "torch_corners", 8).expect("torch_corners");
    let torch_scores = floats(&refv, "torch_scores", 4);
    assert_eq!(c.has_scores, torch_scores.is_some(), "scores output");

    let (rel, scores) = det.infer_raw(&frame).expect("inference");
    for (i, (r, t)) in rel.iter().zip(&torch_corners).enumerate() {
        assert!(
            (r - t).abs() <= TOL,
            "corner value {i}: rust {r} vs torch {t} (|diff| {} > {TOL})",
            (r - t).abs()
        );
    }
    if let Some(ts) = torch_scores {
        for (i, (r, t)) in scores.iter().zip(&ts).enumerate() {
            assert!((r - t).abs() <= TOL, "score {i}: rust {r} vs torch {t}");
        }
    }
    // The model's output is in the image and in range (a sanity check of the
    // export, not of the training).
    assert!(
        rel.iter()
            .all(|v| v.is_finite() && (-0.05..=1.05).contains(v)),
        "{rel:?}"
    );
}
