//! Helpers shared by the integration tests, one module per area. The
//! grouped crate `tests/it` mounts them all; a crate of its own (the
//! allocation-counting tests, `onnx_library`) mounts the one it needs with
//! `#[path]`.

pub mod ctl;
pub mod dataset;
pub mod fault;
pub mod onnx;
pub mod servo;
pub mod users;

use std::path::PathBuf;
use std::process::{Command, Output};

/// A fresh, empty scratch folder for this process: `name` must be unique
/// among the tests of a crate (tests of every area share the process).
pub fn scratch_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ibvsd-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run the real `ibvsd` binary with `args` and insist that it succeeds
/// (the failure message carries both of its streams).
/// `ibvsd run --sim --lockstep --iterations N --config CONFIG`, ready for
/// more arguments and the caller's environment and pipes.
pub fn lockstep_run(iterations: u32, config: &std::path::Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ibvsd"));
    c.args(["run", "--sim", "--lockstep", "--iterations"])
        .arg(iterations.to_string())
        .arg("--config")
        .arg(config);
    c
}

pub fn ibvsd_ok(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(args)
        .output()
        .expect("run ibvsd");
    assert!(
        out.status.success(),
        "ibvsd {args:?}: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}
