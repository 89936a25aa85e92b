//! What a user reads on every run: a piped `ibvsd run --sim --lockstep`
//! with the shipped ONNX model writes plain text to stderr (no ANSI escape
//! byte), no ONNX Runtime INFO line and no iceoryx2 config warning; with
//! `--log` the logs open up again.

use std::path::Path;
use std::process::{Command, Output, Stdio};

use ibvsd::config::{Config, DetectorKind};

/// A sim config with the ONNX detector, its own ctl socket and State
/// service, written under `dir`.
fn onnx_config(dir: &Path, name: &str) -> std::path::PathBuf {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = DetectorKind::Onnx;
    cfg.detector.model = Some(crate::common::onnx::root().join("models/keypoints-rt.onnx"));
    cfg.detector.threads = 1;
    cfg.ctl.socket = dir.join("ctl.sock");
    cfg.telemetry.service = format!("ibvsd-clean/{}/{name}/state", std::process::id());
    let p = dir.join("ibvsd.toml");
    std::fs::write(&p, cfg.to_toml_string().unwrap()).unwrap();
    p
}

/// Run the real binary for 40 lockstep cycles (40 frames through the
/// network), stdout and stderr piped, with no log settings from the
/// caller's environment. `ORT_LOG=info` makes ONNX Runtime emit its INFO
/// lines, so that the default filter is what keeps them out.
fn run(config: &Path, extra: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(extra)
        .args([
            "run",
            "--sim",
            "--lockstep",
            "--iterations",
            "40",
            "--config",
        ])
        .arg(config)
        .env_remove("RUST_LOG")
        .env_remove("IOX2_LOG_LEVEL")
        .env("ORT_LOG", "info")
        .env("ORT_DYLIB_PATH", crate::common::onnx::library())
        .stdin(Stdio::null())
        .output()
        .expect("run ibvsd");
    assert!(
        out.status.success(),
        "ibvsd run: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Lines that ort forwarded from ONNX Runtime at INFO (their span is `ort`).
fn ort_info_lines(stderr: &str) -> Vec<&str> {
    stderr
        .lines()
        .filter(|l| l.contains(" INFO ") && (l.contains("ort{") || l.contains("ort::")))
        .collect()
}

fn iceoryx2_config_warnings(stderr: &str) -> Vec<&str> {
    stderr
        .lines()
        .filter(|l| l.contains("global_config") || l.contains("No config file was loaded"))
        .collect()
}

#[test]
fn a_piped_onnx_run_writes_plain_quiet_stderr() {
    let dir = crate::common::scratch_dir("clean-output-default");
    let out = run(&onnx_config(&dir, "default"), &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.stderr.contains(&0x1b) && !out.stdout.contains(&0x1b),
        "an ESC byte in the piped output:\n{stderr}"
    );
    assert_eq!(ort_info_lines(&stderr), Vec::<&str>::new(), "{stderr}");
    assert_eq!(
        iceoryx2_config_warnings(&stderr),
        Vec::<&str>::new(),
        "{stderr}"
    );
    // The daemon's own INFO lines still come through, and the run happened.
    assert!(stderr.contains(" INFO "), "no INFO line at all:\n{stderr}");
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("cycles"),
        "no run summary: {}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn log_opens_onnx_runtime_info_lines_again() {
    // The filter test above could pass because ONNX Runtime said nothing:
    // with `--log info` the same run shows its INFO lines, still uncoloured.
    let dir = crate::common::scratch_dir("clean-output-log");
    let out = run(&onnx_config(&dir, "log"), &["--log", "info"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.stderr.contains(&0x1b), "an ESC byte:\n{stderr}");
    assert!(
        !ort_info_lines(&stderr).is_empty(),
        "no ONNX Runtime INFO line with --log info:\n{stderr}"
    );
}

/// A lockstep truth run (ctl socket on, so it logs INFO lines) with stderr
/// on a pipe this test made, and `JOURNAL_STREAM` set to `stream`, or to
/// the pipe's own `device:inode` when `None`. Returns stderr.
fn journal_run(tag: &str, stream: Option<&str>) -> String {
    use std::io::Read;
    use std::os::fd::AsRawFd;
    let dir = crate::common::scratch_dir(&format!("clean-output-journal-{tag}"));
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = DetectorKind::Truth;
    cfg.ctl.socket = dir.join("ctl.sock");
    cfg.telemetry.service = format!("ibvsd-clean/{}/journal-{tag}/state", std::process::id());
    let p = dir.join("ibvsd.toml");
    std::fs::write(&p, cfg.to_toml_string().unwrap()).unwrap();
    let (mut rx, tx) = std::io::pipe().unwrap();
    let mut st: libc::stat = unsafe { std::mem::zeroed() };
    assert_eq!(unsafe { libc::fstat(tx.as_raw_fd(), &mut st) }, 0);
    let own = format!("{}:{}", st.st_dev, st.st_ino);
    let mut child = crate::common::lockstep_run(20, &p)
        .env_remove("RUST_LOG")
        .env("JOURNAL_STREAM", stream.unwrap_or(&own))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(tx)
        .spawn()
        .unwrap();
    let mut text = String::new();
    rx.read_to_string(&mut text).unwrap();
    assert!(child.wait().unwrap().success(), "{text}");
    text
}

#[test]
fn journald_gets_priority_prefixed_plain_lines() {
    let text = journal_run("match", None);
    let lines: Vec<&str> = text.lines().filter(|l| !l.is_empty()).collect();
    assert!(!lines.is_empty(), "no log lines at all");
    for l in &lines {
        let prio = l
            .strip_prefix('<')
            .and_then(|r| r.split_once('>'))
            .and_then(|(n, _)| n.parse::<u8>().ok());
        assert!(
            prio.is_some_and(|p| p <= 7),
            "not `<N>`-prefixed: {l:?}\n{text}"
        );
        // No timestamp, no level word: the journal adds its own.
        assert!(!l.contains("Z  INFO") && !l.contains(" INFO "), "{l:?}");
        assert!(!l.as_bytes().contains(&0x1b), "{l:?}");
    }
    assert!(
        lines.iter().any(|l| l.starts_with("<6>ibvsd")),
        "no INFO line as <6>:\n{text}"
    );
    // Another stream's dev:ino (stderr was inherited, not the journal):
    // the ordinary format.
    let text = journal_run("other", Some("1:1"));
    assert!(text.lines().any(|l| l.contains(" INFO ")), "{text}");
    assert!(!text.lines().any(|l| l.starts_with("<6>")), "{text}");
}
