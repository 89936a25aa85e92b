//! The ONNX detector against the tiny models of tests/data/models: outputs
//! recomputed in Rust to 1e-5, metadata preprocessing honoured, every
//! malformed model a clear load error or `Ok(None)`, never a panic.

use crate::common::onnx::*;
use ibvsd::camera::Frame;
use ibvsd::config::DetectorConfig;
use ibvsd::detect::KeypointDetector;
use ibvsd::detect::onnx::{Layout, OnnxConfig, OnnxDetector, Preprocess};

const TOL: f64 = 1e-5;

fn load(name: &str) -> OnnxDetector {
    OnnxDetector::load(&config(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn valid_model_matches_the_rust_reference_at_model_size() {
    let r = GridReference::load();
    let mut det = load("kp_valid");
    let c = det.contract().clone();
    assert_eq!(
        (c.width, c.height, c.layout, c.has_scores),
        (320, 180, Layout::Nchw, true)
    );
    assert!(
        c.defaulted.is_empty(),
        "all metadata present: {:?}",
        c.defaulted
    );
    for seed in 0..3 {
        let frame = random_frame(320, 180, seed);
        let f = r.features(&frame, &c.preprocess);
        let (corners, scores) = det.infer_raw(&frame).unwrap();
        assert_close(&corners, &r.corners(&f), TOL, "corners");
        assert_close(&scores, &r.scores(&f, &r.bs_valid), TOL, "scores");
    }
}

#[test]
fn valid_model_matches_the_reference_after_area_downscale() {
    let r = GridReference::load();
    let mut det = load("kp_valid");
    let pre = det.contract().preprocess;
    for (w, h) in [(640, 360), (1280, 720), (320, 180), (640, 360)] {
        let frame = random_frame(w, h, u64::from(w));
        let f = r.features(&frame, &pre);
        let (corners, _) = det.infer_raw(&frame).unwrap();
        assert_close(
            &corners,
            &r.corners(&f),
            TOL,
            &format!("corners at {w}x{h}"),
        );
    }
}

#[test]
fn detect_converts_to_frame_pixels_in_model_order() {
    let r = GridReference::load();
    let mut det = load("kp_valid");
    let frame = random_frame(1280, 720, 9);
    let f = r.features(&frame, &det.contract().preprocess);
    let want = r.corners(&f);
    let d = det
        .detect(&frame)
        .unwrap()
        .expect("valid model finds the target");
    for i in 0..4 {
        assert!(
            (d.corners[i][0] - want[2 * i] * 1280.0).abs() < TOL * 1280.0,
            "u{i}"
        );
        assert!(
            (d.corners[i][1] - want[2 * i + 1] * 720.0).abs() < TOL * 720.0,
            "v{i}"
        );
    }
    // The model's order is TL, TR, BR, BL and is kept.
    assert_eq!(ibvsd::keypoints::order_corners(d.corners), d.corners);
    assert!(d.scores.iter().all(|s| *s > 0.5 && *s <= 1.0));
    assert_eq!(det.name(), "onnx");
}

#[test]
fn metadata_preprocessing_is_honoured() {
    let r = GridReference::load();
    // kp_valid declares ImageNet mean/std; kp_nometa (same weights) none.
    let mut valid = load("kp_valid");
    let p = valid.contract().preprocess;
    let want = imagenet();
    assert!((p.scale - want.scale).abs() < 1e-9);
    assert_eq!((p.mean, p.std), (want.mean, want.std));

    let mut plain = load("kp_nometa");
    let c = plain.contract().clone();
    assert_eq!(
        c.preprocess,
        Preprocess::default(),
        "defaults: 1/255, mean 0, std 1"
    );
    assert_eq!(c.layout, Layout::Nchw, "layout read from the shape");
    assert!(!c.has_scores);
    assert_eq!(
        c.defaulted,
        vec![
            "ibvsd.layout",
            "ibvsd.scale",
            "ibvsd.mean",
            "ibvsd.std",
            "ibvsd.corner_order"
        ]
    );

    let frame = random_frame(320, 180, 5);
    let (a, _) = valid.infer_raw(&frame).unwrap();
    let (b, sb) = plain.infer_raw(&frame).unwrap();
    assert_close(
        &a,
        &r.corners(&r.features(&frame, &imagenet())),
        TOL,
        "imagenet",
    );
    assert_close(
        &b,
        &r.corners(&r.features(&frame, &Preprocess::default())),
        TOL,
        "default",
    );
    assert_eq!(sb, [1.0; 4], "no scores output: confidence 1");
    // The two preprocessings give visibly different outputs, so the
    // comparisons above could not pass with the metadata ignored.
    let diff = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(diff > 1e-3, "metadata made no difference ({diff})");
}

#[test]
fn nhwc_model_with_metadata() {
    let r = GridReference::load();
    let mut det = load("kp_nhwc");
    let c = det.contract().clone();
    assert_eq!((c.layout, c.width, c.height), (Layout::Nhwc, 320, 180));
    let want = Preprocess {
        scale: 2.0 / 255.0,
        mean: [1.0; 3],
        std: [1.0; 3],
    };
    assert!((c.preprocess.scale - want.scale).abs() < 1e-9);
    assert_eq!(c.preprocess.mean, want.mean);
    for (w, h) in [(320, 180), (640, 360)] {
        let frame = random_frame(w, h, 11);
        let f = r.features(&frame, &want);
        let (corners, scores) = det.infer_raw(&frame).unwrap();
        assert_close(&corners, &r.corners(&f), TOL, "nhwc corners");
        assert_close(&scores, &r.scores(&f, &r.bs_valid), TOL, "nhwc scores");
    }
}

#[test]
fn malformed_models_are_clear_load_errors() {
    let cases = [
        ("kp_bad_rank", "rank 3"),
        ("kp_bad_channels", "3 (RGB) channels, found 1"),
        ("kp_bad_dtype", "float32"),
        ("kp_no_corners", "no output `corners`"),
        ("kp_bad_order", "corner_order"),
        ("kp_bad_meta", "ibvsd.mean"),
    ];
    for (name, phrase) in cases {
        let cfg = config(name);
        let msg = error_text(OnnxDetector::load(&cfg));
        println!("{name}: {msg}");
        assert!(
            msg.contains(&format!("{name}.onnx")),
            "{name}: error does not name the file: {msg}"
        );
        assert!(
            msg.contains(phrase),
            "{name}: error does not say {phrase:?}: {msg}"
        );
        assert!(msg.contains("contract"), "{name}: {msg}");
    }
}

#[test]
fn implausible_outputs_are_not_found() {
    let frame = random_frame(320, 180, 1);
    for name in ["kp_nan", "kp_outside", "kp_lowscore"] {
        let mut det = load(name);
        let (corners, scores) = det.infer_raw(&frame).unwrap();
        match name {
            "kp_nan" => assert!(corners[3].is_nan()),
            "kp_outside" => assert!(corners[2] > 1.05),
            _ => assert!(scores.iter().all(|s| *s < 0.05)),
        }
        assert_eq!(det.detect(&frame).unwrap(), None, "{name}");
        assert_eq!(det.rejected(), 1);
    }
    // A lower threshold accepts the low-score model's (valid) corners.
    let mut det = load("kp_lowscore");
    det.set_min_score(0.0);
    assert!(det.detect(&frame).unwrap().is_some());
}

#[test]
fn bad_frames_are_input_errors() {
    let mut det = load("kp_valid");
    let mut short = Frame::new(320, 180);
    short.rgb.truncate(100);
    let msg = error_text(det.detect(&short));
    assert!(
        msg.contains("bad input") && msg.contains("320x180"),
        "{msg}"
    );
    let msg = error_text(det.detect(&Frame::new(0, 0)));
    assert!(msg.contains("bad input"), "{msg}");
    // Still works afterwards; odd sizes are resampled (bilinear up, area down).
    for (w, h) in [(100, 50), (333, 201), (1, 1)] {
        assert!(det.infer_raw(&random_frame(w, h, 2)).is_ok(), "{w}x{h}");
    }
}

#[test]
fn missing_model_file_names_the_path() {
    let mut cfg = config("kp_valid");
    cfg.model = root().join("tests/data/models/does_not_exist.onnx");
    let msg = error_text(OnnxDetector::load(&cfg));
    assert!(
        msg.contains("does_not_exist.onnx") && msg.contains("does not exist"),
        "{msg}"
    );
    // A file that is not ONNX at all.
    cfg.model = root().join("tests/data/models/kp_grid_reference.json");
    let msg = error_text(OnnxDetector::load(&cfg));
    assert!(
        msg.contains("kp_grid_reference.json") && msg.contains("cannot load the model"),
        "{msg}"
    );
}

#[test]
fn loads_concurrently_and_runs_on_another_thread() {
    let frame = random_frame(320, 180, 3);
    let outs: Vec<[f32; 8]> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    let mut det = load("kp_valid");
                    det.infer_raw(&frame).unwrap().0
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(
        outs.windows(2).all(|w| w[0] == w[1]),
        "same model, same frame, same output"
    );
    // A detector built here is Send: move it to the vision thread.
    let mut det = load("kp_valid");
    let got = std::thread::spawn(move || det.infer_raw(&random_frame(320, 180, 3)).unwrap().0)
        .join()
        .unwrap();
    assert_eq!(got, outs[0]);
}

#[test]
fn config_from_detector_section() {
    let d = DetectorConfig {
        model: Some(model("kp_valid")),
        threads: 2,
        ort_library: Some(library()),
        use_cuda: false,
        ..DetectorConfig::default()
    };
    let cfg = OnnxConfig::from_detector_config(&d).unwrap();
    assert_eq!(cfg.threads, 2);
    assert_eq!(cfg.library, Some(library()));
    let mut det = OnnxDetector::load(&cfg).unwrap();
    assert!(det.detect(&random_frame(320, 180, 0)).unwrap().is_some());
    // Unset: the shipped model of this checkout (above target/).
    let shipped = OnnxConfig::from_detector_config(&DetectorConfig::default()).unwrap();
    assert!(
        shipped.model.ends_with("models/keypoints-rt.onnx"),
        "{shipped:?}"
    );
    // Configured but missing: refused, naming it, never replaced.
    let missing = DetectorConfig {
        model: Some("/nonexistent/mine.onnx".into()),
        ..DetectorConfig::default()
    };
    let msg = error_text(OnnxConfig::from_detector_config(&missing));
    assert!(msg.contains("/nonexistent/mine.onnx"), "{msg}");
}

#[test]
fn cuda_request_falls_back_to_cpu() {
    // The CPU wheel has no CUDA provider library: registration fails, the
    // detector logs it and runs on the CPU with the same results.
    let mut cfg = config("kp_valid");
    cfg.use_cuda = true;
    let mut det = OnnxDetector::load(&cfg).unwrap();
    let lib = cfg.library.clone().unwrap();
    let cuda_provider = lib.with_file_name("libonnxruntime_providers_cuda.so");
    if !cuda_provider.exists() {
        assert!(!det.uses_cuda(), "CPU-only wheel cannot give CUDA");
    }
    let frame = random_frame(320, 180, 4);
    let mut cpu = load("kp_valid");
    let (a, b) = (
        det.infer_raw(&frame).unwrap(),
        cpu.infer_raw(&frame).unwrap(),
    );
    assert_close(&a.0, &b.0.map(f64::from), 1e-5, "cuda vs cpu corners");
}
