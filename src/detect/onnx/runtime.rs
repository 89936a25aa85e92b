//! The ONNX Runtime shared library and ort's process-wide environment.
//!
//! `ort` is built with `load-dynamic`: nothing is linked or downloaded at
//! build time, and `libonnxruntime.so` is opened at run time from the
//! `onnxruntime==1.31.1` pip wheel. A process can hold exactly one loaded
//! library and one ort `Environment` (ort refuses a second), so the first
//! successful [`runtime`] call wins and later calls share it; a call naming
//! a different library file after that is an error rather than a silent
//! mix-up.
//!
//! Where the library comes from, in order: the `detector.ort_library`
//! config key, the `ORT_DYLIB_PATH` environment variable, then the usual
//! Python site-packages folders (searched by file name: the daemon never runs
//! Python). `scripts/find-ort` prints the same path for shells and tests.

use std::ffi::CStr;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::environment::Environment;

/// The ONNX Runtime minor version this build was written and tested for.
pub const EXPECTED_VERSION_PREFIX: &str = "1.31.";

/// File name of the library inside the wheel's `onnxruntime/capi/` folder.
pub const WHEEL_LIBRARY_NAME: &str = "libonnxruntime.so.1.31.1";

/// Where the library path came from (for logs and errors).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LibrarySource {
    /// `detector.ort_library` in the config.
    Config,
    /// The `ORT_DYLIB_PATH` environment variable.
    Env,
    /// Found in a Python site-packages folder.
    Discovered,
}

impl std::fmt::Display for LibrarySource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LibrarySource::Config => "config key detector.ort_library",
            LibrarySource::Env => "environment variable ORT_DYLIB_PATH",
            LibrarySource::Discovered => "onnxruntime wheel in site-packages",
        })
    }
}

/// Why the runtime could not be set up. Converted to `DetectError::Load` by
/// the detector; public so tools can print it on its own.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// No path configured and none found.
    #[error(
        "ONNX Runtime library not found: set detector.ort_library or ORT_DYLIB_PATH, or install \
         the wheel with `pip install onnxruntime==1.31.1` (scripts/setup does); searched: {searched}"
    )]
    NotFound {
        /// The folders that were searched, comma-separated.
        searched: String,
    },
    /// The configured path does not exist.
    #[error("ONNX Runtime library {path} (from {source_name}) does not exist")]
    Missing {
        /// The path given.
        path: PathBuf,
        /// Where it came from.
        source_name: LibrarySource,
    },
    /// dlopen failed or the file is not ONNX Runtime.
    #[error("ONNX Runtime library {path} (from {source_name}) cannot be used: {reason}")]
    Unusable {
        /// The path given.
        path: PathBuf,
        /// Where it came from.
        source_name: LibrarySource,
        /// What failed.
        reason: String,
    },
    /// The library reports a version other than 1.31.x.
    #[error(
        "ONNX Runtime library {path} reports version {found}, but ibvsd needs {EXPECTED_VERSION_PREFIX}x \
         (pip install onnxruntime==1.31.1)"
    )]
    WrongVersion {
        /// The path given.
        path: PathBuf,
        /// The version it reported.
        found: String,
    },
    /// The process already loaded a different library file.
    #[error(
        "ONNX Runtime is already loaded in this process from {loaded}; cannot also load {requested} \
         (one library per process)"
    )]
    AlreadyLoaded {
        /// The library in use.
        loaded: PathBuf,
        /// The one asked for now.
        requested: PathBuf,
    },
    /// ort failed to create its environment.
    #[error("ONNX Runtime from {path}: cannot create the environment: {reason}")]
    Environment {
        /// The library path.
        path: PathBuf,
        /// ort's message.
        reason: String,
    },
}

/// The loaded library and ort's environment, shared by every session of the
/// process.
#[derive(Debug)]
pub struct Runtime {
    /// ort's environment; `Session::builder(&env)` takes it.
    pub env: Environment,
    /// Canonical path of the loaded library.
    pub path: PathBuf,
    /// Version string the library reported, e.g. "1.31.1".
    pub version: String,
}

static RUNTIME: OnceLock<Runtime> = OnceLock::new();
/// Serialises first-time loading; failures leave `RUNTIME` empty so a later
/// call with a correct path can still succeed.
static INIT: Mutex<()> = Mutex::new(());

/// Chooses the library path: `configured`, else `ORT_DYLIB_PATH`, else the
/// pip wheel in a site-packages folder. Checks only that the file exists.
pub fn resolve_library(
    configured: Option<&Path>,
) -> Result<(PathBuf, LibrarySource), RuntimeError> {
    let env = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty());
    let (path, source_name) = match (configured, env) {
        (Some(p), _) => (p.to_path_buf(), LibrarySource::Config),
        (None, Some(p)) => (PathBuf::from(p), LibrarySource::Env),
        (None, None) => {
            let dirs = site_packages_dirs();
            return match dirs
                .iter()
                .map(|d| d.join("onnxruntime").join("capi").join(WHEEL_LIBRARY_NAME))
                .find(|p| p.is_file())
            {
                Some(p) => Ok((p, LibrarySource::Discovered)),
                None => Err(RuntimeError::NotFound {
                    searched: dirs
                        .iter()
                        .map(|d| d.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                }),
            };
        }
    };
    if !path.is_file() {
        return Err(RuntimeError::Missing { path, source_name });
    }
    Ok((path, source_name))
}

/// Python site-packages folders where pip puts wheels, most specific first:
/// an active virtualenv, the user's, pyenv's, then the system's.
pub fn site_packages_dirs() -> Vec<PathBuf> {
    let mut prefixes: Vec<PathBuf> = Vec::new();
    if let Some(v) = std::env::var_os("VIRTUAL_ENV") {
        prefixes.push(PathBuf::from(v));
    }
    let home = std::env::var_os("HOME").map(PathBuf::from);
    if let Some(h) = &home {
        prefixes.push(h.join(".local"));
    }
    let pyenv_root = std::env::var_os("PYENV_ROOT")
        .map(PathBuf::from)
        .or_else(|| home.as_ref().map(|h| h.join(".pyenv")));
    if let Some(root) = pyenv_root {
        prefixes.extend(sorted_children(&root.join("versions"), |_| true));
    }
    prefixes.extend(["/usr/local", "/usr", "/opt/venv", "/opt/conda"].map(PathBuf::from));

    let mut dirs = Vec::new();
    for prefix in prefixes {
        for py in sorted_children(&prefix.join("lib"), |n| n.starts_with("python3")) {
            for leaf in ["site-packages", "dist-packages"] {
                let d = py.join(leaf);
                if d.is_dir() {
                    dirs.push(d);
                }
            }
        }
    }
    // Debian's python3-* packages.
    let debian = PathBuf::from("/usr/lib/python3/dist-packages");
    if debian.is_dir() {
        dirs.push(debian);
    }
    dirs
}

/// Sub-folders of `dir` whose names pass `keep`, newest name first (so a
/// python3.12 folder is tried before python3.11).
fn sorted_children(dir: &Path, keep: impl Fn(&str) -> bool) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_str().is_some_and(&keep))
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    v.reverse();
    v
}

/// Reads the version string a candidate library reports through
/// `OrtGetApiBase()->GetVersionString()`, before ort is let near it: ort
/// itself only rejects *older* libraries, and its loader cannot be undone
/// once it has accepted one.
pub fn library_version(path: &Path) -> Result<String, String> {
    type GetApiBase = unsafe extern "C" fn() -> *const ort::sys::OrtApiBase;
    // SAFETY: opening a shared library runs its initialisers; the file is
    // the one the operator configured as ONNX Runtime.
    let lib = unsafe { libloading::Library::new(path) }.map_err(|e| e.to_string())?;
    // SAFETY: the symbol has this C signature in every ONNX Runtime release.
    let get: libloading::Symbol<GetApiBase> = unsafe { lib.get(b"OrtGetApiBase\0") }
        .map_err(|_| "it does not export OrtGetApiBase (not ONNX Runtime)".to_string())?;
    // SAFETY: OrtGetApiBase takes no arguments and returns a static struct.
    let base = unsafe { get() };
    if base.is_null() {
        return Err("OrtGetApiBase returned null".into());
    }
    // SAFETY: base is non-null and points to the library's static OrtApiBase;
    // GetVersionString returns a static NUL-terminated string.
    let version = unsafe {
        let s = ((*base).GetVersionString)();
        if s.is_null() {
            return Err("GetVersionString returned null".into());
        }
        CStr::from_ptr(s).to_string_lossy().into_owned()
    };
    // The library stays loaded while ort uses it; dropping our handle only
    // drops one reference.
    drop(lib);
    Ok(version)
}

/// The process-wide runtime, loading the library on first use. Thread-safe
/// and idempotent: later calls return the same [`Runtime`] as long as they
/// resolve to the same library file.
pub fn runtime(configured: Option<&Path>) -> Result<&'static Runtime, RuntimeError> {
    let (path, source_name) = resolve_library(configured)?;
    let canonical = std::fs::canonicalize(&path).map_err(|e| RuntimeError::Unusable {
        path: path.clone(),
        source_name,
        reason: e.to_string(),
    })?;
    let _guard = INIT.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(rt) = RUNTIME.get() {
        return if rt.path == canonical {
            Ok(rt)
        } else {
            Err(RuntimeError::AlreadyLoaded {
                loaded: rt.path.clone(),
                requested: path,
            })
        };
    }
    let version = library_version(&canonical).map_err(|reason| RuntimeError::Unusable {
        path: path.clone(),
        source_name,
        reason,
    })?;
    if !version.starts_with(EXPECTED_VERSION_PREFIX) {
        return Err(RuntimeError::WrongVersion {
            path,
            found: version,
        });
    }
    let builder = ort::init_from(&canonical).map_err(|e| RuntimeError::Unusable {
        path: path.clone(),
        source_name,
        reason: e.to_string(),
    })?;
    let env = builder
        .with_name("ibvsd")
        .build()
        .map_err(|e| RuntimeError::Environment {
            path: path.clone(),
            reason: e.to_string(),
        })?;
    tracing::info!(
        library = %canonical.display(),
        %version,
        from = %source_name,
        "loaded ONNX Runtime"
    );
    Ok(RUNTIME.get_or_init(|| Runtime {
        env,
        path: canonical,
        version,
    }))
}

/// The runtime if some earlier call loaded it.
pub fn loaded() -> Option<&'static Runtime> {
    RUNTIME.get()
}
