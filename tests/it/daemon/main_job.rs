//! The README's main job, `ibvsd run --sim --lockstep --iterations 1500`,
//! through the real binary on the embedded sim config: it renders the sim
//! camera and runs the shipped ONNX model (real inference on every frame),
//! its summary names that detector first, and it ends in `converged` with
//! the true error (exact projection at the mock's true joints vs s*) under
//! 1 px at 320×180.

use std::process::Stdio;

use ibvsd::config::{Config, DetectorKind};
use ibvsd::telemetry::Mode;

#[test]
fn the_readme_main_job_converges_on_the_shipped_model() {
    let dir = crate::common::scratch_dir("main-job");
    let mut cfg = Config::embedded_sim().unwrap();
    assert_eq!(
        cfg.detector.kind,
        DetectorKind::Onnx,
        "the main job runs the network"
    );
    // The embedded config as it is, but for names another run on this
    // machine could hold at the same time.
    cfg.ctl.socket = dir.join("ctl.sock");
    cfg.telemetry.service = format!("ibvsd-main-job/{}/state", std::process::id());
    let cfg_path = dir.join("sim.toml");
    std::fs::write(&cfg_path, cfg.to_toml_string().unwrap()).unwrap();
    let csv = dir.join("run.csv");
    let out = crate::common::lockstep_run(1500, &cfg_path)
        .arg("--record")
        .arg(&csv)
        .env("ORT_DYLIB_PATH", crate::common::onnx::library())
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let first = stdout.lines().next().unwrap_or_default();
    assert!(
        first.starts_with("detector: onnx (") && first.ends_with("models/keypoints-rt.onnx)"),
        "first summary line: {first}"
    );

    let true_error: f64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("sim: final true feature error "))
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no true error in the summary:\n{stdout}"));
    println!("{stdout}");
    assert!(true_error < 1.0, "final true error {true_error} px");

    // The record agrees with the summary: it ends converged, and it first
    // converged where the summary says.
    let states = ibvsd::telemetry::csv::read_file(&csv).unwrap();
    assert_eq!(states.len(), 1500);
    assert!(
        states[0].error_norm > 50.0,
        "starts far: {}",
        states[0].error_norm
    );
    assert_eq!(states.last().unwrap().mode(), Mode::Converged);
    let first_converged = states
        .iter()
        .find(|s| s.mode() == Mode::Converged)
        .unwrap()
        .sequence;
    let line = stdout
        .lines()
        .find(|l| l.starts_with("mode at the end: "))
        .unwrap_or_else(|| panic!("no mode line:\n{stdout}"));
    assert!(
        line.starts_with(&format!(
            "mode at the end: converged; converged at cycle {first_converged}, t = "
        )),
        "{line}"
    );
    // Once converged it stays converged: the threshold is above the
    // detector's noise (no chatter back to servoing).
    let k = states
        .iter()
        .position(|s| s.mode() == Mode::Converged)
        .unwrap();
    assert!(
        states[k..].iter().all(|s| s.mode() == Mode::Converged),
        "left converged after cycle {first_converged}"
    );
}
