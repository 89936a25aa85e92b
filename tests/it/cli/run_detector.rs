//! `ibvsd run --detector`: the override reaches the daemon (the summary's
//! first line names what ran), `apriltag` switches the sim scene to the
//! four-tag target, and an impossible choice is a usage error naming why.

use std::process::{Output, Stdio};

use ibvsd::config::Config;

fn run(dir: &std::path::Path, tag: &str, cfg: &Config, extra: &[&str]) -> Output {
    let mut cfg = cfg.clone();
    cfg.ctl.socket = dir.join(format!("{tag}.sock"));
    cfg.telemetry.service = format!("ibvsd-run-detector/{}/{tag}/state", std::process::id());
    let p = dir.join(format!("{tag}.toml"));
    std::fs::write(&p, cfg.to_toml_string().unwrap()).unwrap();
    crate::common::lockstep_run(20, &p)
        .args(extra)
        .env("ORT_DYLIB_PATH", crate::common::onnx::library())
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn first_line(o: &Output) -> String {
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .next()
        .unwrap_or_default()
        .to_owned()
}

#[test]
fn the_summary_names_the_detector_the_flag_chose() {
    let dir = crate::common::scratch_dir("run-detector");
    let sim = Config::embedded_sim().unwrap();
    assert_eq!(
        first_line(&run(&dir, "truth", &sim, &["--detector", "truth"])),
        "detector: truth (exact projected corners, no image processing)"
    );
    assert_eq!(
        first_line(&run(&dir, "quad", &sim, &["--detector", "quad"])),
        "detector: quad (robust)"
    );
    // The tags are found in the four-tag scene: the run servoes, no fault.
    let csv = dir.join("tags.csv");
    let o = run(
        &dir,
        "tags",
        &sim,
        &["--detector", "apriltag", "--record", csv.to_str().unwrap()],
    );
    assert_eq!(
        first_line(&o),
        "detector: apriltag (tag36h11, ids 0-3, sim four-tag scene)"
    );
    let states = ibvsd::telemetry::csv::read_file(&csv).unwrap();
    assert!(
        states
            .iter()
            .all(|s| s.features_valid == 1 && s.faults & ibvsd::telemetry::fault::DETECTOR == 0),
        "the tags were not seen in every frame"
    );
    // No flag: the config's own detector (the embedded one is the network).
    let first = first_line(&run(&dir, "onnx", &sim, &[]));
    assert!(first.starts_with("detector: onnx ("), "{first}");
}

#[test]
fn truth_on_a_real_camera_is_a_usage_error() {
    let dir = crate::common::scratch_dir("run-detector-bad");
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.camera.source = ibvsd::config::CameraSource::V4l2;
    cfg.detector.kind = ibvsd::config::DetectorKind::Quad;
    let o = run(&dir, "bad", &cfg, &["--detector", "truth"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--detector truth") && err.contains("camera.source"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}
