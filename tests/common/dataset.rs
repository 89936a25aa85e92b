//! Helpers of the dataset tool tests: scratch folders and small generated
//! datasets.

#![allow(dead_code)]

use std::path::PathBuf;

use ibvsd::config::Config;
use ibvsd::dataset::generate::{GenerateOptions, generate};

/// A fresh scratch folder (removed first if left over).
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ibvsd-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Generate `count` images (trajectories of `traj_len`) into a scratch folder.
pub fn dataset(name: &str, count: usize, traj_len: usize, seed: u64) -> PathBuf {
    let d = tmp(name);
    let opts = GenerateOptions {
        count,
        seed,
        traj_len,
        scene_every: traj_len,
        threads: 2,
        ..GenerateOptions::default()
    };
    generate(&Config::embedded_sim().unwrap(), &opts, &d, &|_| {}).unwrap();
    d
}

/// Run the `ibvsd` binary.
pub fn ibvsd(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(args)
        .output()
        .unwrap()
}
