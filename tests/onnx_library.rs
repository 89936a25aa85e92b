//! Finding and loading the ONNX Runtime library: config key, ORT_DYLIB_PATH,
//! auto-discovery, and clear errors naming the path for a missing file, a
//! file that is not ONNX Runtime, a wrong version, and a second library in
//! the same process.
//!
//! One test function on purpose: it changes ORT_DYLIB_PATH, and the loaded
//! library is process-wide, so the steps must run in order and alone (this
//! binary has no other tests).

#[path = "common/onnx.rs"]
mod onnx_common;

use std::path::{Path, PathBuf};

use ibvsd::detect::onnx::runtime::{self, LibrarySource};
use ibvsd::detect::onnx::{OnnxConfig, OnnxDetector};
use onnx_common::*;

fn set_env(v: Option<&Path>) {
    // SAFETY: this binary runs a single test, and nothing else in it reads
    // or writes the environment concurrently.
    unsafe {
        match v {
            Some(p) => std::env::set_var("ORT_DYLIB_PATH", p),
            None => std::env::remove_var("ORT_DYLIB_PATH"),
        }
    }
}

fn cfg(library: Option<PathBuf>) -> OnnxConfig {
    OnnxConfig {
        model: model("kp_valid"),
        library,
        threads: 1,
        use_cuda: false,
    }
}

/// A shared library that exports `OrtGetApiBase` but reports 1.20.0.
fn fake_old_ort(dir: &Path) -> PathBuf {
    let src = dir.join("fake_ort.c");
    std::fs::write(
        &src,
        r#"
        typedef struct { const void* (*GetApi)(unsigned); const char* (*GetVersionString)(void); } OrtApiBase;
        static const void* get_api(unsigned v) { (void)v; return 0; }
        static const char* version(void) { return "1.20.0"; }
        static const OrtApiBase base = { get_api, version };
        const OrtApiBase* OrtGetApiBase(void) { return &base; }
        "#,
    )
    .unwrap();
    let lib = dir.join("libonnxruntime.so.1.20.0");
    let status = std::process::Command::new("cc")
        .args(["-shared", "-fPIC", "-o"])
        .arg(&lib)
        .arg(&src)
        .status()
        .expect("the C compiler `cc` (needed by cargo anyway)");
    assert!(status.success(), "cc failed to build the fake library");
    lib
}

fn libm() -> PathBuf {
    [
        "/lib/x86_64-linux-gnu/libm.so.6",
        "/usr/lib/x86_64-linux-gnu/libm.so.6",
        "/lib64/libm.so.6",
        "/usr/lib64/libm.so.6",
    ]
    .iter()
    .map(PathBuf::from)
    .find(|p| p.is_file())
    .expect("libm.so.6")
}

#[test]
fn library_resolution_and_errors() {
    let real = library();
    let tmp = std::env::temp_dir().join(format!("ibvsd_onnx_library_{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();

    // Precedence: config key over ORT_DYLIB_PATH over discovery.
    set_env(Some(Path::new("/nonexistent/env/libonnxruntime.so")));
    let (p, src) = runtime::resolve_library(Some(&real)).unwrap();
    assert_eq!((p, src), (real.clone(), LibrarySource::Config));
    let msg = error_text(OnnxDetector::load(&cfg(None)));
    assert!(
        msg.contains("/nonexistent/env/libonnxruntime.so")
            && msg.contains("ORT_DYLIB_PATH")
            && msg.contains("does not exist"),
        "{msg}"
    );
    set_env(None);
    let (p, src) =
        runtime::resolve_library(None).expect("the pip wheel is discoverable without Python");
    assert_eq!(src, LibrarySource::Discovered);
    assert_eq!(
        std::fs::canonicalize(&p).unwrap(),
        std::fs::canonicalize(&real).unwrap()
    );

    // Missing file from the config key.
    let msg = error_text(OnnxDetector::load(&cfg(Some(
        "/nonexistent/cfg/libonnxruntime.so".into(),
    ))));
    assert!(
        msg.contains("/nonexistent/cfg/libonnxruntime.so") && msg.contains("detector.ort_library"),
        "{msg}"
    );
    assert!(msg.contains("kp_valid.onnx"), "names the model too: {msg}");

    // A real shared library that is not ONNX Runtime.
    let m = libm();
    let msg = error_text(OnnxDetector::load(&cfg(Some(m.clone()))));
    assert!(
        msg.contains(&m.display().to_string()) && msg.contains("OrtGetApiBase"),
        "{msg}"
    );

    // Not a shared library at all.
    let junk = tmp.join("libonnxruntime.so");
    std::fs::write(&junk, b"not an ELF file").unwrap();
    let msg = error_text(OnnxDetector::load(&cfg(Some(junk.clone()))));
    assert!(
        msg.contains(&junk.display().to_string()) && msg.contains("cannot be used"),
        "{msg}"
    );

    // ONNX Runtime of the wrong version.
    let old = fake_old_ort(&tmp);
    set_env(Some(&old));
    let msg = error_text(OnnxDetector::load(&cfg(None)));
    assert!(
        msg.contains(&old.display().to_string()) && msg.contains("1.20.0") && msg.contains("1.31."),
        "{msg}"
    );
    assert!(runtime::loaded().is_none(), "failed attempts load nothing");

    // The right one through ORT_DYLIB_PATH; then again (idempotent).
    set_env(Some(&real));
    let mut det = OnnxDetector::load(&cfg(None)).unwrap();
    assert!(det.infer_raw(&random_frame(320, 180, 0)).is_ok());
    let rt = runtime::loaded().expect("loaded");
    assert!(rt.version.starts_with("1.31."), "{}", rt.version);
    assert!(OnnxDetector::load(&cfg(Some(real.clone()))).is_ok());
    set_env(None);
    assert!(
        OnnxDetector::load(&cfg(None)).is_ok(),
        "discovery finds the same file"
    );

    // A second, different library file in the same process is refused.
    let copy = tmp.join("libonnxruntime.so.1.31.1");
    std::fs::copy(&real, &copy).unwrap();
    let msg = error_text(OnnxDetector::load(&cfg(Some(copy.clone()))));
    assert!(
        msg.contains("already loaded") && msg.contains(&copy.display().to_string()),
        "{msg}"
    );

    std::fs::remove_dir_all(&tmp).ok();
}
