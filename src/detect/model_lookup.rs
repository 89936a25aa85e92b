//! Where the ONNX keypoint model is found: one lookup order for the
//! service, `--sim` and a checkout of the repo (issue 15):
//!
//! 1. `detector.model` as configured (relative to the working directory);
//! 2. the installed model, [`INSTALLED_MODEL`], where a model of the
//!    user's own tea bag goes;
//! 3. the shipped model beside the binary: `models/` next to it, in
//!    `../share/ibvsd/models/` (an `/usr/bin/ibvsd` install), or in a
//!    folder above it (a repo build in `target/debug/`).
//!
//! A configured path is the only candidate: when the user names a model,
//! running another one (say the shipped model instead of their fine-tuned
//! one) would servo on a detector they did not choose, so a missing file
//! is refused at start-up (fault campaign: missing model file). Steps 2
//! and 3 serve a config without `detector.model`. When nothing is found
//! the error lists every path tried, so the user sees where to put it.

use std::path::{Path, PathBuf};

/// The user's installed model (the fine-tuned one).
pub const INSTALLED_MODEL: &str = "/var/lib/ibvsd/models/keypoints.onnx";

/// The shipped model's file name, in the repo's `models/` and in
/// `/usr/share/ibvsd/models/`.
pub const SHIPPED_MODEL: &str = "keypoints-rt.onnx";

/// Which step of the lookup order gave the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelSource {
    /// `detector.model` as configured.
    Config,
    /// [`INSTALLED_MODEL`].
    Installed,
    /// The shipped model beside the binary.
    Shipped,
}

impl std::fmt::Display for ModelSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ModelSource::Config => "detector.model",
            ModelSource::Installed => "installed model",
            ModelSource::Shipped => "shipped model",
        })
    }
}

/// No model file at any path of the lookup order.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelNotFound {
    /// Every path tried, in order (only the configured one when set).
    pub tried: Vec<PathBuf>,
    /// Whether the one path tried was `detector.model`.
    pub configured: bool,
}

impl std::error::Error for ModelNotFound {}

impl std::fmt::Display for ModelNotFound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.configured, self.tried.as_slice()) {
            (true, [p]) => write!(
                f,
                "detector.model {} does not exist or is not a file",
                p.display()
            ),
            _ => {
                let tried: Vec<String> =
                    self.tried.iter().map(|p| p.display().to_string()).collect();
                write!(f, "no keypoint model found; tried {}", tried.join(", "))
            }
        }
    }
}

/// The lookup order's candidate paths, for the configured path, the
/// installed model's path (normally [`INSTALLED_MODEL`]) and the running
/// binary at `exe`.
pub fn candidates(
    configured: Option<&Path>,
    installed: &Path,
    exe: Option<&Path>,
) -> Vec<(PathBuf, ModelSource)> {
    if let Some(c) = configured {
        return vec![(c.to_path_buf(), ModelSource::Config)];
    }
    let mut out = vec![(installed.to_path_buf(), ModelSource::Installed)];
    if let Some(dir) = exe.and_then(Path::parent) {
        out.push((dir.join("models").join(SHIPPED_MODEL), ModelSource::Shipped));
        out.push((
            dir.join("../share/ibvsd/models").join(SHIPPED_MODEL),
            ModelSource::Shipped,
        ));
        // target/debug/ibvsd and target/debug/deps/… of a checkout.
        for up in dir.ancestors().skip(1).take(3) {
            out.push((up.join("models").join(SHIPPED_MODEL), ModelSource::Shipped));
        }
    }
    out
}

/// The first existing regular file of `candidates`.
pub fn first_existing(
    candidates: &[(PathBuf, ModelSource)],
) -> Result<(PathBuf, ModelSource), ModelNotFound> {
    candidates
        .iter()
        .find(|(p, _)| p.is_file())
        .cloned()
        .ok_or_else(|| ModelNotFound {
            tried: candidates.iter().map(|(p, _)| p.clone()).collect(),
            configured: candidates
                .first()
                .is_some_and(|(_, s)| *s == ModelSource::Config),
        })
}

/// The model for `configured` (`detector.model`) by the lookup order,
/// with the step that gave it.
pub fn resolve(configured: Option<&Path>) -> Result<(PathBuf, ModelSource), ModelNotFound> {
    let exe = std::env::current_exe().ok();
    first_existing(&candidates(
        configured,
        Path::new(INSTALLED_MODEL),
        exe.as_deref(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ibvsd-lookup-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn the_configured_model_wins_over_the_others() {
        let d = tmp("config");
        let m = d.join("mine.onnx");
        std::fs::write(&m, b"x").unwrap();
        std::fs::create_dir_all(d.join("bin/models")).unwrap();
        std::fs::write(d.join("bin/models").join(SHIPPED_MODEL), b"x").unwrap();
        let c = candidates(
            Some(&m),
            &d.join("installed.onnx"),
            Some(&d.join("bin/ibvsd")),
        );
        assert_eq!(first_existing(&c).unwrap(), (m, ModelSource::Config));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_missing_configured_model_is_not_replaced() {
        let d = tmp("missing");
        std::fs::create_dir_all(d.join("bin/models")).unwrap();
        std::fs::write(d.join("bin/models").join(SHIPPED_MODEL), b"x").unwrap();
        let absent = d.join("absent.onnx");
        let c = candidates(
            Some(&absent),
            &d.join("installed.onnx"),
            Some(&d.join("bin/ibvsd")),
        );
        assert_eq!(first_existing(&c).unwrap_err().tried, vec![absent]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn unset_the_installed_model_comes_before_the_shipped_one() {
        let d = tmp("shipped");
        // An /usr-like tree: bin/ibvsd and share/ibvsd/models/.
        std::fs::create_dir_all(d.join("bin")).unwrap();
        let shipped = d.join("share/ibvsd/models").join(SHIPPED_MODEL);
        std::fs::create_dir_all(shipped.parent().unwrap()).unwrap();
        std::fs::write(&shipped, b"x").unwrap();
        let installed = d.join("installed.onnx");
        let c = candidates(None, &installed, Some(&d.join("bin/ibvsd")));
        let (p, s) = first_existing(&c).unwrap();
        assert_eq!(s, ModelSource::Shipped);
        assert_eq!(p.canonicalize().unwrap(), shipped.canonicalize().unwrap());
        std::fs::write(&installed, b"x").unwrap();
        let (p, s) = first_existing(&c).unwrap();
        assert_eq!((p, s), (installed, ModelSource::Installed));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_repo_build_finds_models_above_target() {
        let d = tmp("repo");
        std::fs::create_dir_all(d.join("models")).unwrap();
        std::fs::write(d.join("models").join(SHIPPED_MODEL), b"x").unwrap();
        let c = candidates(
            None,
            &d.join("installed.onnx"),
            Some(&d.join("target/debug/ibvsd")),
        );
        let (p, s) = first_existing(&c).unwrap();
        assert_eq!(
            (p, s),
            (d.join("models").join(SHIPPED_MODEL), ModelSource::Shipped)
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn nothing_found_names_every_path_tried() {
        let d = tmp("none");
        let installed = d.join("installed.onnx");
        let c = candidates(None, &installed, Some(&d.join("bin/ibvsd")));
        let e = first_existing(&c).unwrap_err();
        assert_eq!(e.tried.len(), c.len());
        let text = e.to_string();
        for (p, _) in &c {
            assert!(text.contains(&p.display().to_string()), "{text}");
        }
        assert!(text.starts_with("no keypoint model found"), "{text}");
        // A configured path says so; a folder is not a model.
        std::fs::create_dir_all(d.join("dir.onnx")).unwrap();
        let c = candidates(Some(&d.join("dir.onnx")), &installed, None);
        let text = first_existing(&c).unwrap_err().to_string();
        assert!(
            text.starts_with("detector.model") && text.contains("dir.onnx"),
            "{text}"
        );
        assert!(text.contains("does not exist"), "{text}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
