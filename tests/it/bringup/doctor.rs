//! `ibvsd doctor` on this machine (no U2D2, no camera: CI has neither) and
//! against the mock servo chain on a pty: every check is reported, the
//! missing camera and serial device are problems with a fix (exit 1), not
//! a failure of the tool, and the servos' models and firmware are read
//! when a port answers.

use std::process::Command;
use std::sync::Arc;

use ibvs_sim::servos::{ChainConfig, MockChain};
use ibvsd::clock::StepClock;

const CHECKS: [&str; 11] = [
    "config",
    "serial device",
    "FTDI latency_timer",
    "servos",
    "video device",
    "RLIMIT_RTPRIO",
    "RLIMIT_MEMLOCK",
    "ONNX Runtime",
    "keypoint model",
    "iceoryx2 /dev/shm",
    "iceoryx2 service folder",
];

fn doctor(config: &std::path::Path) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(["doctor", "--config", config.to_str().unwrap()])
        .env("ORT_DYLIB_PATH", crate::common::onnx::library())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The line of check `name` in doctor's output.
fn line_of(out: &str, name: &str) -> String {
    out.lines()
        .find(|l| l.contains(&format!("] {name}:")))
        .unwrap_or_else(|| panic!("{name} missing:\n{out}"))
        .to_string()
}

#[test]
fn reports_every_check_and_the_missing_devices_on_this_machine() {
    let dir = std::env::temp_dir().join(format!("ibvsd-doctor-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("robot.toml");
    // The shipped robot config, with devices that cannot exist here.
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/omx.toml"))
        .unwrap()
        .replace(
            "device = \"/dev/video0\"",
            "device = \"/dev/video-ibvsd-missing\"",
        );
    let text = format!("{text}\n");
    std::fs::write(&cfg, &text).unwrap();
    let mut c = ibvsd::config::Config::load(&cfg).unwrap();
    assert_eq!(c.servo.backend, ibvsd::config::ServoBackend::Serial);
    c.servo.port = dir.join("ttyUSB-missing");
    std::fs::write(&cfg, c.to_toml_string().unwrap()).unwrap();

    let (code, out, err) = doctor(&cfg);
    assert_eq!(code, Some(1), "{out}\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    for name in CHECKS {
        assert!(
            out.lines().any(|l| l.contains(&format!("] {name}"))),
            "{name} missing:\n{out}"
        );
    }
    let line = |name: &str| line_of(&out, name);
    assert!(line("serial device").starts_with("[PROBLEM]"), "{out}");
    assert!(line("video device").starts_with("[PROBLEM]"), "{out}");
    assert!(line("video device").contains("/dev/video-ibvsd-missing"));
    assert!(line("servos").starts_with("[n.a."), "{out}");
    assert!(out.contains("fix: plug in the U2D2"), "{out}");
    // The shipped config's model path is not installed here: a problem
    // naming it, with the install command.
    let model = line("keypoint model");
    assert!(model.starts_with("[PROBLEM]"), "{out}");
    assert!(
        model.contains("/usr/share/ibvsd/models/keypoints-rt.onnx"),
        "{model}"
    );
    assert!(
        out.contains("install -Dm644 models/keypoints-rt.onnx"),
        "{out}"
    );
    // Unset: the checkout's shipped model, which loads.
    c.detector.model = None;
    std::fs::write(&cfg, c.to_toml_string().unwrap()).unwrap();
    let (_, out, _) = doctor(&cfg);
    let model = line_of(&out, "keypoint model");
    assert!(
        model.starts_with("[ok") && model.contains("shipped model"),
        "{out}"
    );
    // A file that is not a model is reported, not a panic.
    let junk = dir.join("junk.onnx");
    std::fs::write(&junk, b"not a model").unwrap();
    c.detector.model = Some(junk.clone());
    std::fs::write(&cfg, c.to_toml_string().unwrap()).unwrap();
    let (_, out, err) = doctor(&cfg);
    let model = line_of(&out, "keypoint model");
    assert!(
        model.starts_with("[PROBLEM]")
            && model.contains("junk.onnx")
            && model.contains("does not load"),
        "{out}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.contains("fix: plug the ZED mini"), "{out}");
    // A config that does not load is reported too, and the checks go on.
    let (code, out, _) = doctor(&dir.join("absent.toml"));
    assert_eq!(code, Some(1));
    assert!(out.starts_with("[PROBLEM] config:"), "{out}");
    assert!(out.contains("] video device"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reads_models_and_firmware_from_the_mock_chain() {
    let clock = StepClock::new();
    let chain = MockChain::spawn(ChainConfig::default(), Arc::new(clock)).unwrap();
    let dir = std::env::temp_dir().join(format!("ibvsd-doctor-mock-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("robot.toml");
    std::fs::write(
        &cfg,
        format!(
            "[servo]\nbackend = \"serial\"\nport = \"{}\"\n",
            chain.tty_path().display()
        ),
    )
    .unwrap();
    let (_, out, err) = doctor(&cfg);
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        out.lines()
            .any(|l| l.starts_with("[ok     ] serial device")),
        "{out}"
    );
    for id in [11, 12, 13, 14, 15] {
        let l = out
            .lines()
            .find(|l| l.contains(&format!("servo {id} (")))
            .unwrap_or_else(|| panic!("{out}"));
        assert!(
            l.starts_with("[ok") && l.contains("model 1020, firmware 46"),
            "{l}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
