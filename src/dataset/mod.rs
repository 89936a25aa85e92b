//! Dataset tools after the paper (arXiv 2409.13668, Sec. III): collect
//! images from the wrist camera while the arm moves at random
//! ([`generate`]), label the tea bag's corners automatically with Canny
//! edges ([`label`]), multiply the data by flips and a 180° rotation with
//! the corner relabelling of DESIGN.md ([`augment`]), split by trajectory
//! into train/test and k folds ([`split`]), and measure a detector against
//! the labels ([`eval`]). The on-disk layout they share is [`format`](mod@format).

pub mod augment;
pub mod error;
pub mod eval;
pub mod format;
pub mod generate;
pub mod label;
pub mod metrics;
pub mod split;

pub use error::DatasetError;
