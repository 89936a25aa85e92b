//! `ibvsd dataset split`: whole trajectories per split and fold, folds
//! partition train, the test fraction is met, reproducible from the seed.

use std::collections::{HashMap, HashSet};

use crate::common::dataset::{ibvsd, tmp};
use ibvsd::dataset::format::{self, FrameRow, FramesTable};
use ibvsd::dataset::split::{SplitOptions, split, split_groups};

fn items(n_traj: u64, sizes: impl Fn(u64) -> usize) -> Vec<(String, u64)> {
    let mut v = Vec::new();
    for t in 0..n_traj {
        for _ in 0..sizes(t) {
            v.push((format::image_name(v.len()), t));
        }
    }
    v
}

#[test]
fn groups_never_straddle_and_folds_partition_train() {
    let it = items(97, |t| 3 + (t % 11) as usize);
    let group: HashMap<&str, u64> = it.iter().map(|(f, g)| (f.as_str(), *g)).collect();
    let opts = SplitOptions {
        test: 0.1,
        folds: 7,
        seed: 5,
    };
    let s = split_groups(&it, &opts).unwrap();
    assert_eq!(s.train.len() + s.test.len(), it.len());
    let test_groups: HashSet<u64> = s.test.iter().map(|f| group[f.as_str()]).collect();
    let train_groups: HashSet<u64> = s.train.iter().map(|f| group[f.as_str()]).collect();
    assert!(test_groups.is_disjoint(&train_groups));
    assert_eq!(test_groups.len() + train_groups.len(), 97);
    let frac = s.test.len() as f64 / it.len() as f64;
    assert!((frac - 0.1).abs() < 0.03, "test fraction {frac}");
    // Folds: disjoint, union = train, no group in two folds, balanced.
    let mut union: Vec<String> = s.folds.iter().flatten().cloned().collect();
    union.sort();
    let mut train = s.train.clone();
    train.sort();
    assert_eq!(union, train);
    let mut seen: HashMap<u64, usize> = HashMap::new();
    for (k, f) in s.folds.iter().enumerate() {
        for file in f {
            let g = group[file.as_str()];
            assert_eq!(
                *seen.entry(g).or_insert(k),
                k,
                "trajectory {g} in two folds"
            );
        }
    }
    let sizes: Vec<usize> = s.folds.iter().map(Vec::len).collect();
    let (lo, hi) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
    assert!(hi - lo <= 13, "folds unbalanced: {sizes:?}");
    // Reproducible; another seed differs.
    assert_eq!(split_groups(&it, &opts).unwrap(), s);
    let other = split_groups(&it, &SplitOptions { seed: 6, ..opts }).unwrap();
    assert_ne!(other.test, s.test);
}

#[test]
fn bad_options_are_refused() {
    let it = items(5, |_| 2);
    let e = split_groups(
        &it,
        &SplitOptions {
            test: 1.0,
            folds: 2,
            seed: 0,
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("--test"), "{e}");
    let e = split_groups(
        &it,
        &SplitOptions {
            test: 0.2,
            folds: 7,
            seed: 0,
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("7 folds"), "{e}");
}

#[test]
fn writes_lists_and_cli_reports_errors() {
    let d = tmp("split-files");
    std::fs::create_dir_all(&d).unwrap();
    let table = FramesTable {
        extra_columns: vec![],
        rows: (0..40)
            .map(|i| FrameRow {
                file: format::image_name(i),
                trajectory: (i / 4) as u64,
                q: [0.0; 4],
                scene_seed: 0,
                source: format::image_name(i),
                extra: vec![],
            })
            .collect(),
    };
    format::write_frames(&d.join("frames.csv"), &table).unwrap();
    // A stale fold from an earlier 9-fold split must disappear.
    std::fs::create_dir_all(d.join("splits")).unwrap();
    std::fs::write(d.join("splits/fold9.txt"), "images/00000.png\n").unwrap();
    let s = split(
        &d,
        &SplitOptions {
            test: 0.2,
            folds: 3,
            seed: 1,
        },
    )
    .unwrap();
    assert_eq!(
        format::read_list(&d.join("splits/test.txt")).unwrap(),
        s.test
    );
    assert_eq!(
        format::read_list(&d.join("splits/train.txt")).unwrap(),
        s.train
    );
    for k in 1..=3 {
        assert_eq!(
            format::read_list(&d.join(format!("splits/fold{k}.txt"))).unwrap(),
            s.folds[k - 1]
        );
    }
    assert!(!d.join("splits/fold9.txt").exists());
    assert_eq!(s.test.len(), 8);

    let out = ibvsd(&[
        "dataset",
        "split",
        d.to_str().unwrap(),
        "--folds",
        "3",
        "--test",
        "0.2",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Missing folder, malformed frames.csv: one clear error line, exit 1.
    let out = ibvsd(&["dataset", "split", "/nonexistent/ds"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/ds") && err.contains("does not exist"),
        "{err}"
    );
    let mut text = std::fs::read_to_string(d.join("frames.csv")).unwrap();
    text = text.replacen("images/00003.png,0,", "images/00003.png,zero,", 1);
    std::fs::write(d.join("frames.csv"), text).unwrap();
    let out = ibvsd(&["dataset", "split", d.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("frames.csv:5:") && err.contains("trajectory"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let _ = std::fs::remove_dir_all(d);
}
