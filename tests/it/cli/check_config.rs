//! `ibvsd check-config` on the shipped and the malformed configs, through
//! the real binary: exit codes, stderr naming file, key path and reason,
//! and the resolved output round-tripping.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ibvsd::config::Config;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn check_config(file: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .arg("check-config")
        .arg(file)
        .env_remove("RUST_LOG")
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("run ibvsd")
}

/// Each malformed config and what its error must say: the key path and the
/// reason (the file name is checked for all). `missing.toml` does not
/// exist on purpose.
const BAD: &[(&str, &[&str])] = &[
    (
        "unknown_key.toml",
        &[":3:1:", "loop.rate_hzz", "unknown key"],
    ),
    ("unknown_section.toml", &["camra", "unknown key"]),
    (
        "wrong_type.toml",
        &[":3:11:", "loop.rate_hz", "invalid type", "expected f64"],
    ),
    (
        "bad_variant.toml",
        &["camera.source", "unknown variant `usb`"],
    ),
    (
        "nan_gain.toml",
        &[":3:8:", "ibvs.gain", "must be a finite number, got NaN"],
    ),
    (
        "inf_focal_length.toml",
        &["camera.intrinsics.fx", "finite", "inf"],
    ),
    (
        "negative_rate.toml",
        &[":2:11:", "loop.rate_hz", "(0, 1000] Hz, got -200"],
    ),
    (
        "three_corners.toml",
        &["ibvs.desired.corners", "exactly 4 corners", "got 3"],
    ),
    (
        "corner_outside_image.toml",
        &[
            ":6:60:",
            "ibvs.desired.corners[3]",
            "outside the 1280×720 image",
        ],
    ),
    ("desired_both.toml", &["ibvs.desired", "not both"]),
    (
        "dh_wrong_length.toml",
        &["robot.dh", "exactly 4 entries", "got 5", "[4]"],
    ),
    ("q0_extra_entry.toml", &["sim.q0", "exactly 4", "got 5"]),
    (
        "watchdog_off.toml",
        &["servo.bus_watchdog_ms", "allow_no_watchdog"],
    ),
    (
        "syntax_error.toml",
        &[":5:8:", "servo", "TOML syntax error"],
    ),
    (
        "duplicate_ids.toml",
        &[":2:16:", "servo.ids[2]", "id 12 is used twice"],
    ),
    (
        "joint_limit_min_gt_max.toml",
        &["robot.joint_limits[1]", "min must be < max"],
    ),
    (
        "watchdog_not_multiple_of_20.toml",
        &["servo.bus_watchdog_ms", "multiple of 20", "50"],
    ),
    (
        "bad_baud.toml",
        &["servo.baud", "115201 is not a Dynamixel baud rate"],
    ),
    (
        "truth_on_real_camera.toml",
        &[
            "detector.kind",
            "camera.source = \"sim\"",
            "this is its default",
        ],
    ),
    ("missing.toml", &["cannot read config file", "No such file"]),
];

fn bad_dir() -> PathBuf {
    root().join("tests/data/configs/bad")
}

#[test]
fn every_bad_config_exits_2_naming_file_key_and_reason() {
    let mut failures = Vec::new();
    for (name, expected) in BAD {
        let file = bad_dir().join(name);
        let out = check_config(&file);
        let stderr = String::from_utf8_lossy(&out.stderr);
        let mut problems = Vec::new();
        if out.status.code() != Some(2) {
            problems.push(format!("exit status {:?}, want 2", out.status.code()));
        }
        if !out.stdout.is_empty() {
            problems.push("printed to stdout".into());
        }
        if !stderr.contains(&*file.to_string_lossy()) {
            problems.push("does not name the file".into());
        }
        for s in *expected {
            if !stderr.contains(s) {
                problems.push(format!("lacks {s:?}"));
            }
        }
        for s in ["panicked", "backtrace", "RUST_BACKTRACE"] {
            if stderr.contains(s) {
                problems.push(format!("contains {s:?}"));
            }
        }
        if stderr.lines().count() != 1 {
            problems.push("is not a single line".into());
        }
        if !problems.is_empty() {
            failures.push(format!(
                "{name}: {}\n  stderr: {stderr}",
                problems.join("; ")
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn the_table_covers_exactly_the_bad_files() {
    let mut on_disk: Vec<String> = std::fs::read_dir(bad_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = BAD
        .iter()
        .map(|(n, _)| n.to_string())
        .filter(|n| n != "missing.toml")
        .collect();
    listed.sort();
    assert_eq!(on_disk, listed, "every file in bad/ needs an expectation");
    assert!(!bad_dir().join("missing.toml").exists());
    assert!(listed.len() >= 12);
}

fn good_configs() -> Vec<PathBuf> {
    let mut files = vec![
        root().join("config/sim.toml"),
        root().join("config/omx.toml"),
    ];
    for e in std::fs::read_dir(root().join("tests/data/configs/good")).unwrap() {
        files.push(e.unwrap().path());
    }
    files
}

#[test]
fn shipped_and_good_configs_pass_and_round_trip() {
    for file in good_configs() {
        let out = check_config(&file);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{}: {stderr}", file.display());
        let resolved = String::from_utf8(out.stdout).unwrap();
        let loaded = Config::load(&file).unwrap();
        let back = Config::from_str(&resolved, "resolved")
            .unwrap_or_else(|e| panic!("{}: resolved output does not parse: {e}", file.display()));
        assert_eq!(back, loaded, "{}", file.display());
        // Resolving the resolved file changes nothing.
        let tmp = std::env::temp_dir().join(format!(
            "ibvsd-resolved-{}-{}",
            std::process::id(),
            file.file_name().unwrap().to_string_lossy()
        ));
        std::fs::write(&tmp, &resolved).unwrap();
        let again = check_config(&tmp);
        std::fs::remove_file(&tmp).ok();
        assert_eq!(again.status.code(), Some(0));
        assert_eq!(String::from_utf8(again.stdout).unwrap(), resolved);
    }
}

#[test]
fn embedded_sim_is_config_sim_toml() {
    assert_eq!(
        Config::embedded_sim().unwrap(),
        Config::load(root().join("config/sim.toml")).unwrap()
    );
}

#[test]
fn omx_is_the_real_robot() {
    use ibvsd::config::{CameraSource, Crop, DetectorKind, ServoBackend};
    let c = Config::load(root().join("config/omx.toml")).unwrap();
    assert_eq!(c.camera.source, CameraSource::V4l2);
    assert_eq!(
        (c.camera.width, c.camera.height, c.camera.crop),
        (2560, 720, Crop::LeftHalf)
    );
    assert_eq!(c.camera.image_size(), [1280, 720]);
    assert_eq!(c.detector.kind, DetectorKind::Onnx);
    assert!(c.detector.model.is_some());
    assert_eq!(c.servo.backend, ServoBackend::Serial);
    assert_eq!(c.servo.port, Path::new("/dev/ttyUSB0"));
    // Same geometry and goal as the sim.
    let sim = Config::embedded_sim().unwrap();
    assert_eq!(c.robot, sim.robot);
    assert_eq!(c.ibvs.desired, sim.ibvs.desired);
    assert_eq!(c.camera.intrinsics, sim.camera.intrinsics);
}

#[test]
fn usage_errors_exit_2_without_panicking() {
    let out = Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .arg("check-config")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
}
