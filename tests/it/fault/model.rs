//! Fault campaign, model rows: the ONNX keypoint model missing or of the
//! wrong shape (refused at start-up, before the arm is ever commanded), and
//! a model that starts giving NaN or out-of-image corners, or a detector
//! that fails, mid-run (the loop holds). The tiny models are
//! tests/data/models/kp_*.onnx (train/make_test_models.py).

use std::path::PathBuf;

use crate::common::fault::{Lockstep, Row, campaign_config, flag_names, record};
use ibvsd::config::{Config, DetectorKind};
use ibvsd::detect::onnx::{OnnxConfig, OnnxDetector};
use ibvsd::telemetry::{Mode, fault};

const N: u64 = 100;

fn model(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/models")
        .join(format!("{name}.onnx"))
}

/// ORT_DYLIB_PATH if set, else `scripts/find-ort` (scripts/setup installs
/// the wheel: a missing library is a failure, not a skip).
fn library() -> PathBuf {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    let out = std::process::Command::new(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scripts/find-ort"),
    )
    .output()
    .expect("run scripts/find-ort");
    assert!(
        out.status.success(),
        "ONNX Runtime not installed (scripts/setup)"
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

fn onnx_config(model_name: &str) -> Config {
    let mut cfg = campaign_config();
    cfg.ctl.enabled = false;
    cfg.detector.kind = DetectorKind::Onnx;
    cfg.detector.model = Some(model(model_name));
    cfg.detector.ort_library = Some(library());
    cfg.detector.threads = 1;
    cfg
}

fn start_up_refused(model_name: &str, fault_text: &str, must_say: &[&str]) {
    let cfg = onnx_config(model_name);
    let err = match Lockstep::try_new(&cfg, false) {
        Ok(_) => panic!("{model_name}: the daemon started"),
        Err(e) => e.to_string(),
    };
    for s in must_say {
        assert!(
            err.contains(s),
            "{model_name}: error does not say {s:?}: {err}"
        );
    }
    let mut row = Row::new("model", fault_text, "reject");
    row.observed = format!("start-up refused: {err}");
    row.nonzero_allowed = "n/a: the loop never starts";
    row.notes = "the build fails before the control loop exists; the servos only ever got \
                 the start-up sequence's zero goal"
        .into();
    record(&row);
}

#[test]
fn missing_model_file_is_refused_at_start_up() {
    start_up_refused(
        "does_not_exist",
        "model file missing",
        &["does_not_exist.onnx", "does not exist"],
    );
    // Not ONNX at all (a JSON file): also a clear load error.
    let mut cfg = onnx_config("kp_valid");
    cfg.detector.model = Some(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/models/kp_grid_reference.json"),
    );
    let err = Lockstep::try_new(&cfg, false).err().expect("refused");
    assert!(err.to_string().contains("kp_grid_reference.json"), "{err}");
}

#[test]
fn wrong_shape_models_are_refused_at_start_up() {
    start_up_refused(
        "kp_bad_rank",
        "model output of the wrong shape (rank)",
        &["kp_bad_rank.onnx", "contract"],
    );
    start_up_refused(
        "kp_bad_channels",
        "model input of the wrong shape (channels)",
        &["kp_bad_channels.onnx", "contract"],
    );
}

/// Servo on the truth detector over rendered frames (a frame every 5th
/// cycle), then swap in the broken model before cycle N.
fn swapped_mid_run(model_name: &str, fault_text: &str) {
    let mut cfg = campaign_config();
    cfg.ctl.enabled = false;
    cfg.sim.render_every = 5;
    let timeout_cycles = 100; // ibvs.feature_timeout_s = 0.5
    let mut l = Lockstep::new(&cfg, true);
    l.run(N);
    assert_eq!(l.mode(), Mode::Servoing);
    let det = OnnxDetector::load(&OnnxConfig {
        model: model(model_name),
        library: Some(library()),
        threads: 1,
        use_cuda: false,
    })
    .unwrap();
    l.detector.replace_with(Box::new(det));
    let n = l
        .run_until(timeout_cycles + 20, |s| s.mode() == Mode::Holding)
        .expect("holding");
    assert!(n <= timeout_cycles + 5, "held after {n} cycles");
    let safe = l.next_cycle();
    l.run(200);
    assert_eq!(l.mode(), Mode::Holding);
    l.assert_still_since(safe, model_name);
    let o = l.outcome(N);
    assert!(o.cycles_to_safe <= timeout_cycles + 5, "{o:?}");
    let flags = l.faults();
    assert_ne!(flags & fault::STALE_FEATURES, 0);
    let mut row = Row::new("model", fault_text, "hold").with_outcome(&o);
    row.nonzero_allowed = "until the feature timeout (0.5 s = 100 cycles): the output is \
                           rejected as \"not found\", the last good features are propagated";
    row.observed = format!(
        "every output rejected; holding after {n} cycles ({}), 200 more cycles of zeros",
        flag_names(flags)
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn nan_outputs_mid_run_hold() {
    swapped_mid_run("kp_nan", "model starts giving NaN corners mid-run");
}

#[test]
fn outputs_outside_the_image_mid_run_hold() {
    swapped_mid_run(
        "kp_outside",
        "model starts giving corners outside the image mid-run",
    );
}

#[test]
fn detector_errors_hold_at_once_and_resume() {
    let mut cfg = campaign_config();
    cfg.ctl.enabled = false;
    let mut l = Lockstep::new(&cfg, false);
    l.run(N);
    l.detector.set_failing(true);
    l.run(100);
    let states = l.states();
    for s in &states[N as usize..] {
        assert_eq!(s.mode(), Mode::Holding, "cycle {}", s.sequence);
        assert_ne!(s.faults & fault::DETECTOR, 0);
    }
    l.assert_still_since(N, "detector error");
    let o = l.outcome(N);
    l.detector.set_failing(false);
    let back = l
        .run_until(10, |s| s.mode() == Mode::Servoing)
        .expect("resumes on the next good detection");
    assert!(l.d.vision_flags().detector_errors() >= 100);
    let mut row = Row::new(
        "model",
        "detector inference fails (error) for 100 frames",
        "hold",
    )
    .with_outcome(&o);
    row.observed = format!(
        "holding from the first error (DETECTOR); servoing {back} cycle(s) after it clears"
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}
