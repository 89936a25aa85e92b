//! `ibvsd dataset split`: train/test and k-fold lists, grouped by
//! trajectory.
//!
//! Neighbouring frames of one robot trajectory (and an image's augmented
//! copies, which keep its trajectory id) are nearly the same picture: if
//! they straddled train and test the test error would measure memory, not
//! generalisation. So the unit of splitting is the trajectory: groups are
//! shuffled with the seed, whole groups go to the test set until it holds
//! the asked fraction of frames, and the rest are dealt to the folds, each
//! group to the fold with the fewest frames so far (folds stay balanced).
//! The folds partition train.txt.

use std::collections::BTreeMap;
use std::path::Path;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::DatasetError;
use super::format::{self, FRAMES_CSV, LABELS_CSV, SPLITS_DIR};

/// How to split.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplitOptions {
    /// Fraction of frames in the test set, [0, 1).
    pub test: f64,
    /// Number of folds of the training set (≥ 1).
    pub folds: usize,
    /// Shuffle seed.
    pub seed: u64,
}

impl Default for SplitOptions {
    fn default() -> Self {
        Self {
            test: 0.1,
            folds: 7,
            seed: 0,
        }
    }
}

/// The lists `split` computed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Splits {
    /// Training files (union of the folds), in dataset order.
    pub train: Vec<String>,
    /// Test files, in dataset order.
    pub test: Vec<String>,
    /// Fold k's files, in dataset order.
    pub folds: Vec<Vec<String>>,
    /// Number of trajectories.
    pub groups: usize,
    /// Trajectories in the test set.
    pub test_groups: usize,
}

/// Split `(file, group)` pairs (pure; [`split`] reads and writes the files).
pub fn split_groups(items: &[(String, u64)], opts: &SplitOptions) -> Result<Splits, DatasetError> {
    if !(opts.test.is_finite() && (0.0..1.0).contains(&opts.test)) {
        return Err(DatasetError::Argument {
            arg: "--test",
            reason: format!("{} must be in [0, 1)", opts.test),
        });
    }
    if !(1..=1000).contains(&opts.folds) {
        return Err(DatasetError::Argument {
            arg: "--folds",
            reason: format!("{} must be in 1..=1000", opts.folds),
        });
    }
    let mut sizes: BTreeMap<u64, usize> = BTreeMap::new();
    for (_, g) in items {
        *sizes.entry(*g).or_insert(0) += 1;
    }
    let mut groups: Vec<u64> = sizes.keys().copied().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    groups.shuffle(&mut rng);
    let total = items.len();
    let want_test = (opts.test * total as f64).round() as usize;
    let mut test_set = std::collections::HashSet::new();
    let mut n_test = 0;
    let mut rest = Vec::new();
    for g in groups {
        // Stop at the group that gets closest to the asked size.
        let s = sizes[&g];
        let closer = (n_test + s).abs_diff(want_test) < n_test.abs_diff(want_test);
        if n_test < want_test && closer {
            test_set.insert(g);
            n_test += s;
        } else {
            rest.push(g);
        }
    }
    if rest.len() < opts.folds {
        return Err(DatasetError::Argument {
            arg: "--folds",
            reason: format!(
                "{} folds need at least as many training trajectories, there are {}",
                opts.folds,
                rest.len()
            ),
        });
    }
    let mut fold_of = std::collections::HashMap::new();
    let mut fold_size = vec![0usize; opts.folds];
    for g in &rest {
        let k = (0..opts.folds)
            .min_by_key(|&k| (fold_size[k], k))
            .unwrap_or(0);
        fold_size[k] += sizes[g];
        fold_of.insert(*g, k);
    }
    let mut out = Splits {
        train: Vec::new(),
        test: Vec::new(),
        folds: vec![Vec::new(); opts.folds],
        groups: sizes.len(),
        test_groups: test_set.len(),
    };
    for (file, g) in items {
        if test_set.contains(g) {
            out.test.push(file.clone());
        } else {
            out.train.push(file.clone());
            out.folds[fold_of[g]].push(file.clone());
        }
    }
    Ok(out)
}

/// Split the dataset in `dir` by the trajectories of its frames.csv and
/// write `dir/splits/{train,test,fold1..}.txt`.
pub fn split(dir: &Path, opts: &SplitOptions) -> Result<Splits, DatasetError> {
    format::require_dir(dir)?;
    let frames = format::read_frames(&dir.join(FRAMES_CSV))?;
    let labels_path = dir.join(LABELS_CSV);
    if labels_path.exists() {
        let labels = format::read_labels(&labels_path)?;
        let in_frames: std::collections::HashSet<&str> =
            frames.rows.iter().map(|r| r.file.as_str()).collect();
        if let Some(l) = labels.iter().find(|l| !in_frames.contains(l.file.as_str())) {
            return Err(DatasetError::Inconsistent {
                path: dir.join(FRAMES_CSV),
                reason: format!("{} is in labels.csv but not in frames.csv", l.file),
            });
        }
    }
    let items: Vec<(String, u64)> = frames
        .rows
        .iter()
        .map(|r| (r.file.clone(), r.trajectory))
        .collect();
    let splits = split_groups(&items, opts)?;
    let sdir = dir.join(SPLITS_DIR);
    std::fs::create_dir_all(&sdir).map_err(|e| DatasetError::io(&sdir, e))?;
    // Old fold files of a split with more folds would be stale.
    if let Ok(entries) = std::fs::read_dir(&sdir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with("fold") && name.ends_with(".txt") {
                std::fs::remove_file(e.path()).map_err(|err| DatasetError::io(e.path(), err))?;
            }
        }
    }
    format::write_list(&sdir.join("train.txt"), &splits.train)?;
    format::write_list(&sdir.join("test.txt"), &splits.test)?;
    for (k, f) in splits.folds.iter().enumerate() {
        format::write_list(&sdir.join(format!("fold{}.txt", k + 1)), f)?;
    }
    Ok(splits)
}
