//! Independent-client conformance: ROBOTIS's official `dynamixel_sdk`
//! (Python) against the `ibvs-sim servos` binary over its pty link.
//!
//! Fails — does not skip — when python3 or dynamixel_sdk is missing:
//! `scripts/setup` installs it (scripts/requirements-test.txt) and CI runs it.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        // SIGTERM so the binary removes its link, then reap it.
        // SAFETY: plain kill(2) on our own child's pid.
        unsafe {
            libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM);
        }
        for _ in 0..100 {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn python() -> &'static str {
    "python3"
}

#[test]
fn dynamixel_sdk_talks_to_the_mock_chain() {
    let probe = Command::new(python())
        .args(["-c", "import dynamixel_sdk"])
        .output()
        .expect("python3 is required for this test (scripts/setup)");
    assert!(
        probe.status.success(),
        "python package dynamixel_sdk is missing: run scripts/setup \
         (pip install -r scripts/requirements-test.txt): {}",
        String::from_utf8_lossy(&probe.stderr)
    );

    let dir = std::env::temp_dir().join(format!("ibvs-sim-sdk-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("ttyDXL");
    let mut child = Command::new(env!("CARGO_BIN_EXE_ibvs-sim"))
        .args(["servos", "--ids", "11,12,13,14,15", "--link"])
        .arg(&link)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn ibvs-sim");
    let stdout = child.stdout.take().unwrap();
    let sim = Sim(child);
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let tty = PathBuf::from(line.trim());
    assert!(tty.starts_with("/dev/"), "ibvs-sim printed {line:?}");
    assert_eq!(std::fs::read_link(&link).unwrap(), tty);

    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/python/sdk_conformance.py"
    );
    let out = Command::new(python())
        .arg(script)
        .arg(&link)
        .args(["--ids", "11,12,13,14,15", "--joints", "11,12,13,14"])
        .output()
        .expect("run sdk_conformance.py");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "sdk_conformance.py failed:\n{text}");
    assert!(text.contains("checks passed"), "{text}");

    drop(sim);
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "the link must be removed on SIGTERM"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
