//! The paper's experiment in lockstep with real perception: the sim camera
//! renders the scene from the mock arm's true pose, a classical detector
//! finds the corners in those pixels, and the loop servoes on them. The
//! verdict is the *true* error (exact projection at the true joints vs
//! s*), not the loop's own ‖e‖, which includes the detector's error.
//!
//! A frame every 10th cycle (20 Hz) with feature propagation between, so a
//! debug build stays within a minute.

use ibvsd::config::{Config, DetectorKind, SimTarget};
use ibvsd::control::sink::SharedVecSink;
use ibvsd::daemon::{Daemon, RunOptions};
use ibvsd::telemetry::{Mode, fault};

const ITERATIONS: usize = 1500;

fn paper_config(kind: DetectorKind) -> Config {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.ibvs.convergence_px = 0.2;
    cfg.ctl.enabled = false;
    cfg.detector.kind = kind;
    cfg.sim.render_every = 10;
    cfg
}

/// Run the paper's 1500 iterations; returns (true error at the start, at
/// the end, the loop's final ‖e‖) and checks the run stayed healthy.
fn run(cfg: &Config) -> (f64, f64, f64) {
    let sink = SharedVecSink::new();
    let opts = RunOptions {
        sim: true,
        lockstep: true,
        ..RunOptions::default()
    };
    let mut d = Daemon::build(cfg, &opts, Some(Box::new(sink.clone()))).expect("daemon builds");
    let e0 = d.true_error_px().expect("target in view at q0");
    for _ in 0..ITERATIONS {
        d.control.cycle();
    }
    let e_true = d.true_error_px().expect("target in view at the end");
    let states = sink.states();
    assert_eq!(states.len(), ITERATIONS);
    for s in &states {
        assert!(
            matches!(s.mode(), Mode::Servoing | Mode::Converged),
            "cycle {}: mode {:?}, faults {:#x}",
            s.sequence,
            s.mode(),
            s.faults
        );
        assert_eq!(s.faults & fault::DETECTOR, 0, "cycle {}", s.sequence);
    }
    let last = states.last().unwrap().error_norm;
    d.control.shutdown().unwrap();
    (e0, e_true, last)
}

#[test]
fn quad_detector_servoes_to_the_goal() {
    let cfg = paper_config(DetectorKind::Quad);
    let (e0, e, loop_e) = run(&cfg);
    println!("quad: true error {e0:.2} px → {e:.3} px (loop's ‖e‖ {loop_e:.3} px)");
    assert!(e0 > 50.0, "starts far from the goal: {e0}");
    assert!(e < 1.5, "final true error {e} px");
}

#[test]
fn apriltag_detector_servoes_to_the_goal_on_the_four_tag_scene() {
    let mut cfg = paper_config(DetectorKind::Apriltag);
    cfg.sim.target = SimTarget::Apriltags;
    let (e0, e, loop_e) = run(&cfg);
    println!("apriltag: true error {e0:.2} px → {e:.3} px (loop's ‖e‖ {loop_e:.3} px)");
    assert!(e0 > 50.0, "starts far from the goal: {e0}");
    assert!(e < 1.5, "final true error {e} px");
}

/// Bar on the final true error for the learned detector: 0.75 px per
/// corner (RMS) at the network's 320×180 input, i.e. 3 px per corner at the
/// loop's 1280×720, as the 8-coordinate norm the probe reports (×2).
///
/// Why not the classical detectors' 1.5: those measure corners sub-pixel in
/// the full 1280×720 frame, so 1.5 (0.75 px per corner at 720p) is their
/// accuracy. The CNN sees the frame downscaled 4× and its error on clean
/// frames of the frozen test set is ~0.6–0.8 px per corner *at its input*
/// (models/MODEL_CARD.md); where the loop settles is that error at one
/// particular view, so a bar of 0.19 px at the input would judge luck at
/// that view, not convergence.
const ONNX_BAR_PX: f64 = 2.0 * 0.75 * (1280.0 / 320.0);

#[test]
fn shipped_onnx_model_servoes_to_the_goal() {
    // The product's own detector: models/keypoints-rt.onnx through ONNX
    // Runtime (library from the onnxruntime wheel that scripts/setup installs).
    let mut cfg = paper_config(DetectorKind::Onnx);
    cfg.detector.model =
        Some(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/keypoints-rt.onnx"));
    let (e0, e, loop_e) = run(&cfg);
    println!("onnx (shipped model): true error {e0:.2} px → {e:.3} px (loop's ‖e‖ {loop_e:.3} px)");
    assert!(e0 > 50.0, "starts far from the goal: {e0}");
    assert!(
        e < ONNX_BAR_PX,
        "final true error {e} px (bar {ONNX_BAR_PX} px)"
    );
}

#[test]
fn truth_detectors_true_error_is_the_loops_error() {
    // With the truth detector and a frame every cycle the two measures
    // agree (up to one cycle of motion): the probe measures what it says.
    let mut cfg = paper_config(DetectorKind::Truth);
    cfg.sim.render_every = 1;
    let opts = RunOptions {
        sim: true,
        lockstep: true,
        ..RunOptions::default()
    };
    let mut d = Daemon::build(&cfg, &opts, None).unwrap();
    for _ in 0..300 {
        d.control.cycle();
    }
    let loop_e = d.control.last_state().error_norm;
    let e = d.true_error_px().unwrap();
    assert!((e - loop_e).abs() < 0.05 * loop_e, "{e} vs {loop_e}");
}

#[test]
fn a_missing_v4l2_device_is_an_error_naming_it() {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.ctl.enabled = false;
    cfg.detector.kind = DetectorKind::Quad;
    cfg.camera.source = ibvsd::config::CameraSource::V4l2;
    cfg.camera.device = "/dev/video-ibvsd-missing".into();
    let opts = RunOptions {
        sim: true,
        lockstep: true,
        ..RunOptions::default()
    };
    let err = Daemon::build(&cfg, &opts, None).unwrap_err().to_string();
    assert!(err.contains("/dev/video-ibvsd-missing"), "{err}");
}
