//! The paper's experiment in lockstep with real perception: the sim camera
//! renders the scene from the mock arm's true pose, a classical detector
//! finds the corners in those pixels, and the loop servoes on them. The
//! verdict is the *true* error (exact projection at the true joints vs
//! s*), not the loop's own ‖e‖, which includes the detector's error.
//!
//! A frame every 10th cycle (20 Hz) with feature propagation between, so a
//! debug build stays within a minute.

use ibvs_sim::render::Split;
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
    run_checked(cfg, true)
}

/// [`run`]; with `strict`, every cycle must be servoing or converged with
/// no detector fault (a look scene may hold for a frame the detector
/// rejects: only where it ends counts there).
fn run_checked(cfg: &Config, strict: bool) -> (f64, f64, f64) {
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
    for s in states.iter().filter(|_| strict) {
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

/// Bar on the final true error for the shipped learned detector on the
/// paper's scene: the model card's claim (0.509 px, the 8-coordinate norm
/// at 1280×720) plus a margin of 0.5 px for the build and platform (ONNX
/// Runtime's threads may sum in another order; the loop then settles at a
/// slightly different view). The previous bar, 6 px, was twelve times the
/// claim and could not have caught a model that lost its sub-pixel corners.
const ONNX_BAR_PX: f64 = 1.0;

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

/// The looks of the closed-loop check: renderer v4 scenes drawn from the
/// held-out appearance families (`[sim] look`, `look_seed`), never seen
/// in training.
const HELD_OUT_LOOKS: [(Split, u64); 5] = [
    (Split::HeldOutPaper, 1),
    (Split::HeldOutTable, 2),
    (Split::HeldOutFont, 3),
    (Split::HeldOutAll, 4),
    (Split::HeldOutAll, 5),
];

/// Issue 14's closed-loop floors for the learned detector on held-out
/// looks: the median final true error ≤ 1 px and every run ≤ 2 px (the
/// 8-coordinate norm at 1280×720, as `true_error_px`).
const LOOK_MEDIAN_BAR_PX: f64 = 1.0;
const LOOK_MAX_BAR_PX: f64 = 2.0;

#[test]
#[ignore = "issue 14 floor not met: the shipped (renderer-v3) model finds the bag in 1 of these 5 \
            held-out looks (0.80 px there, 87.6 px = never moved in the others; models/MODEL_CARD.md)"]
fn shipped_onnx_model_servoes_in_held_out_looks() {
    let mut finals = Vec::new();
    for (split, seed) in HELD_OUT_LOOKS {
        let mut cfg = paper_config(DetectorKind::Onnx);
        cfg.detector.model =
            Some(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/keypoints-rt.onnx"));
        cfg.sim.look = Some(split);
        cfg.sim.look_seed = seed;
        // A frame every 20th cycle (10 Hz): the relief's scalar render keeps
        // five debug runs near a minute.
        cfg.sim.render_every = 20;
        let (e0, e, loop_e) = run_checked(&cfg, false);
        println!(
            "onnx, look {} seed {seed}: true error {e0:.2} px → {e:.3} px (loop's ‖e‖ {loop_e:.3} px)",
            split.name()
        );
        assert!(e0 > 50.0, "starts far from the goal: {e0}");
        finals.push(e);
    }
    finals.sort_by(f64::total_cmp);
    let median = finals[finals.len() / 2];
    println!("final true errors {finals:.3?} px, median {median:.3} px");
    assert!(
        median <= LOOK_MEDIAN_BAR_PX,
        "median {median} px (bar {LOOK_MEDIAN_BAR_PX})"
    );
    assert!(
        finals.iter().all(|e| *e <= LOOK_MAX_BAR_PX),
        "{finals:?} (bar {LOOK_MAX_BAR_PX} px each)"
    );
}
