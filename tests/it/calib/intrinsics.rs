//! `ibvsd calibrate simulate-images` + `ibvsd calibrate intrinsics` on the
//! simulator, where the truth is known: the ZED mini's intrinsics with a
//! barrel distortion, rendered through the renderer's distortion model,
//! detected by OpenCV, fitted by calibrateCamera, written to a config.

use std::process::Command;

use crate::common::{ibvsd_ok as ibvsd, scratch_dir};

#[test]
fn intrinsics_recovered_from_simulated_views_and_written_to_the_config() {
    let dir = scratch_dir("calib-intrinsics");
    let d = dir.to_str().unwrap();
    ibvsd(&[
        "calibrate",
        "simulate-images",
        "--out",
        d,
        "--count",
        "14",
        "--seed",
        "3",
    ]);
    let cfg = dir.join("robot.toml");
    std::fs::write(&cfg, "# my robot\n[servo]\nbackend = \"sim\"\n").unwrap();
    let out = ibvsd(&[
        "calibrate",
        "intrinsics",
        "--images",
        d,
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--json",
        "--write-config",
        cfg.to_str().unwrap(),
    ]);
    let fit: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
    let fit = &fit["fit"];
    let e_fx = (f(fit, "fx") / f(&truth, "fx") - 1.0).abs();
    let e_fy = (f(fit, "fy") / f(&truth, "fy") - 1.0).abs();
    let e_u0 = (f(fit, "u0") - f(&truth, "u0")).abs();
    let e_v0 = (f(fit, "v0") - f(&truth, "v0")).abs();
    let rms = f(fit, "rms_px");
    eprintln!(
        "fx err {:.4} %, fy err {:.4} %, u0 err {e_u0:.3} px, v0 err {e_v0:.3} px, RMS {rms:.3} px",
        e_fx * 100.0,
        e_fy * 100.0
    );
    assert!(e_fx < 0.005 && e_fy < 0.005, "focal error {e_fx} {e_fy}");
    assert!(
        e_u0 < 1.0 && e_v0 < 1.0,
        "principal point error {e_u0} {e_v0}"
    );
    assert!(rms < 0.3, "RMS {rms}");
    let k1 = fit["distortion"][0].as_f64().unwrap();
    assert!(
        (k1 - truth["distortion"][0].as_f64().unwrap()).abs() < 0.01,
        "k1 {k1}"
    );
    let per = fit["per_view_rms_px"].as_array().unwrap();
    assert_eq!(per.len(), 14, "every view detected");
    assert!(per.iter().all(|e| e.as_f64().unwrap() < 0.3));

    // The config now carries the calibration, kept its other keys and
    // comments, and is valid.
    let text = std::fs::read_to_string(&cfg).unwrap();
    assert!(
        text.contains("# my robot") && text.contains("backend = \"sim\""),
        "{text}"
    );
    let c = ibvsd::config::Config::load(&cfg).unwrap();
    let k = &c.camera.intrinsics;
    assert!((k.fx - f(fit, "fx")).abs() < 1e-3 && (k.v0 - f(fit, "v0")).abs() < 1e-3);
    assert_eq!(k.distortion.as_ref().map(Vec::len), Some(5));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_folder_without_boards_is_an_error_not_a_panic() {
    let dir = scratch_dir("calib-empty");
    let blank = vec![128u8; 64 * 48];
    image::save_buffer(dir.join("a.png"), &blank, 64, 48, image::ColorType::L8).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(["calibrate", "intrinsics", "--images", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("0 usable views"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
