//! `ibvsd doctor` on this machine (no U2D2, no camera: CI has neither) and
//! against the mock servo chain on a pty: every check is reported, the
//! missing camera and serial device are problems with a fix (exit 1), not
//! a failure of the tool, and the servos' models and firmware are read
//! when a port answers.

use std::process::Command;
use std::sync::Arc;

use ibvs_sim::servos::{ChainConfig, MockChain};
use ibvsd::clock::StepClock;

const CHECKS: [&str; 10] = [
    "config",
    "serial device",
    "FTDI latency_timer",
    "servos",
    "video device",
    "RLIMIT_RTPRIO",
    "RLIMIT_MEMLOCK",
    "ONNX Runtime",
    "iceoryx2 /dev/shm",
    "iceoryx2 service folder",
];

fn doctor(config: &std::path::Path) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(["doctor", "--config", config.to_str().unwrap()])
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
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
    let line = |name: &str| {
        out.lines()
            .find(|l| l.contains(&format!("] {name}:")))
            .unwrap()
            .to_string()
    };
    assert!(line("serial device").starts_with("[PROBLEM]"), "{out}");
    assert!(line("video device").starts_with("[PROBLEM]"), "{out}");
    assert!(line("video device").contains("/dev/video-ibvsd-missing"));
    assert!(line("servos").starts_with("[n.a."), "{out}");
    assert!(out.contains("fix: plug in the U2D2"), "{out}");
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
