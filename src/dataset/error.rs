//! Why a dataset tool failed. Every variant names the file (and line, key or
//! value) that was wrong, so a broken dataset can be fixed from the message.

use std::path::PathBuf;

/// Errors of the dataset tools (`ibvsd dataset …`, `ibvsd eval`).
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file or folder could not be read, written or created.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A dataset folder (or a file it must hold) does not exist.
    #[error("{path}: does not exist ({what})")]
    Missing {
        /// The path that was expected.
        path: PathBuf,
        /// What it should have been.
        what: &'static str,
    },
    /// The output folder already holds a dataset: tools never overwrite one.
    #[error("{path}: already holds a dataset ({file} exists); choose another --out or remove it")]
    Exists {
        /// The output folder.
        path: PathBuf,
        /// The file found there.
        file: &'static str,
    },
    /// A CSV or list file has a malformed header or line.
    #[error("{path}:{line}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number (1 is the header).
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// An image could not be decoded or encoded.
    #[error("{path}: {reason}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// An image does not have the size the dataset says.
    #[error("{path}: image is {got_w}x{got_h}, expected {want_w}x{want_h} (meta.json size)")]
    ImageSize {
        /// The image file.
        path: PathBuf,
        /// Its width.
        got_w: u32,
        /// Its height.
        got_h: u32,
        /// The expected width.
        want_w: u32,
        /// The expected height.
        want_h: u32,
    },
    /// A tool argument is out of range.
    #[error("{arg}: {reason}")]
    Argument {
        /// The argument (e.g. `--test`).
        arg: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// The files of a dataset disagree with each other.
    #[error("{path}: {reason}")]
    Inconsistent {
        /// The file that does not match.
        path: PathBuf,
        /// How.
        reason: String,
    },
    /// The configuration could not give the arm, limits or intrinsics.
    #[error("config: {0}")]
    Config(#[from] crate::config::ConvertError),
    /// The renderer refused a scene or camera.
    #[error("render: {0}")]
    Render(#[from] ibvs_sim::render::RenderError),
    /// The frozen test set could not be loaded.
    #[error("{0}")]
    TestSet(#[from] ibvs_sim::render::testset::TestSetError),
    /// A detector could not be built or failed on an image.
    #[error("{0}")]
    Detect(#[from] crate::detect::DetectError),
    /// The sample source is not available.
    #[error("source {source_name}: {reason}")]
    Source {
        /// The source asked for.
        source_name: String,
        /// Why it cannot be used.
        reason: String,
    },
}

impl DatasetError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.into(),
            source,
        }
    }

    /// A parse error at `path:line`.
    pub fn parse(path: impl Into<PathBuf>, line: usize, reason: impl Into<String>) -> Self {
        DatasetError::Parse {
            path: path.into(),
            line,
            reason: reason.into(),
        }
    }
}
