//! `ibvsd dataset generate`: reproducible bytes, labels equal to the
//! projection of the bag's corners through forward kinematics at the
//! recorded joints, grouping into trajectories, and clear errors.

use std::path::Path;

use ibvsd::config::{Config, to_isometry};
use ibvsd::dataset::format::{self, FramesTable};
use ibvsd::dataset::generate::{GenerateOptions, generate};
use ibvsd::keypoints::order_corners;
use nalgebra::Point3;

use crate::common::dataset::tmp;

fn opts(count: usize, seed: u64) -> GenerateOptions {
    GenerateOptions {
        count,
        seed,
        traj_len: 4,
        scene_every: 2,
        threads: 2,
        ..GenerateOptions::default()
    }
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in ["", "images"] {
        let mut names: Vec<_> = std::fs::read_dir(dir.join(sub))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_file())
            .collect();
        names.sort();
        for p in names {
            let rel = p.strip_prefix(dir).unwrap().display().to_string();
            out.push((rel, std::fs::read(&p).unwrap()));
        }
    }
    out
}

fn col(t: &FramesTable, row: usize, name: &str) -> f64 {
    t.rows[row].extra[t.column(name).unwrap()].parse().unwrap()
}

#[test]
fn same_seed_same_bytes_and_labels_are_the_projected_corners() {
    let config = Config::embedded_sim().unwrap();
    let (a, b, c) = (tmp("gen-a"), tmp("gen-b"), tmp("gen-c"));
    let s = generate(&config, &opts(10, 7), &a, &|_| {}).unwrap();
    assert_eq!((s.images, s.trajectories), (10, 3));
    // Other thread count, same bytes.
    let mut o = opts(10, 7);
    o.threads = 1;
    generate(&config, &o, &b, &|_| {}).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.len(), 13, "10 images + labels, frames, meta");
    assert!(fa == fb, "same seed must give identical files");
    generate(&config, &opts(10, 8), &c, &|_| {}).unwrap();
    assert!(files(&c) != fa, "another seed gives other images");

    let labels = format::read_labels(&a.join("labels.csv")).unwrap();
    let frames = format::read_frames(&a.join("frames.csv")).unwrap();
    let meta = format::read_meta(&a.join("meta.json")).unwrap();
    assert_eq!(meta.size, [320, 180]);
    assert_eq!(meta.count, 10);
    assert_eq!(meta.renderer_version, ibvs_sim::render::RENDERER_VERSION);
    assert_eq!(labels.len(), 10);
    let arm = config.arm().unwrap();
    let limits = config.joint_limits().unwrap();
    let k = meta.intrinsics;
    for (i, (l, f)) in labels.iter().zip(&frames.rows).enumerate() {
        assert_eq!(l.file, format::image_name(i));
        assert_eq!(f.file, l.file);
        assert_eq!(f.source, l.file);
        assert_eq!(f.trajectory, (i / 4) as u64, "4 frames per trajectory");
        assert!(limits.contains(&f.q), "joints within limits: {:?}", f.q);
        // Independent ground truth: FK at the recorded joints, the bag's
        // recorded rectangle, a pinhole projection, the contract order.
        let pose = to_isometry(&arm.camera_pose(&f.q));
        let (cx, cy, yaw) = (
            col(&frames, i, "bag_x"),
            col(&frames, i, "bag_y"),
            col(&frames, i, "bag_yaw"),
        );
        let (hl, hw) = (
            col(&frames, i, "bag_length") / 2.0,
            col(&frames, i, "bag_width") / 2.0,
        );
        let (s, c) = yaw.sin_cos();
        let px = [[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]].map(|[x, y]| {
            let p = pose.inverse() * Point3::new(cx + c * x - s * y, cy + s * x + c * y, 0.0);
            [k.fx * p.x / p.z + k.u0, k.fy * p.y / p.z + k.v0]
        });
        let truth = order_corners(px);
        for (j, t) in truth.iter().enumerate() {
            let rel = [t[0] / 320.0, t[1] / 180.0];
            for a in 0..2 {
                assert!(
                    (rel[a] - l.corners[j][a]).abs() < 1e-9,
                    "{}: corner {} {:?} vs FK {:?}",
                    l.file,
                    j + 1,
                    l.corners[j],
                    rel
                );
                // Whole bag in view.
                assert!(
                    (0.0..1.0).contains(&l.corners[j][a]),
                    "{}: {:?}",
                    l.file,
                    l.corners
                );
            }
        }
        let (w, h, rgb) = format::load_rgb(&a.join(&l.file)).unwrap();
        assert_eq!((w, h), (320, 180));
        let mean = rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / rgb.len() as f64;
        let var = rgb
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / rgb.len() as f64;
        assert!(var > 4.0, "{}: image is flat", l.file);
    }
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn refuses_to_overwrite_and_bad_arguments() {
    let config = Config::embedded_sim().unwrap();
    let d = tmp("gen-exists");
    generate(&config, &opts(1, 1), &d, &|_| {}).unwrap();
    let e = generate(&config, &opts(1, 1), &d, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("already holds a dataset"), "{e}");
    let mut o = opts(1, 1);
    o.traj_len = 0;
    let e = generate(&config, &o, &tmp("gen-bad"), &|_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("--traj-len"), "{e}");
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn cli_generate_and_v4l2_is_refused_clearly() {
    let exe = env!("CARGO_BIN_EXE_ibvsd");
    let d = tmp("gen-cli");
    let out = std::process::Command::new(exe)
        .args([
            "dataset", "generate", "--count", "3", "--size", "160x90", "--quiet", "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (w, h, _) = format::load_rgb(&d.join("images/00002.png")).unwrap();
    assert_eq!((w, h), (160, 90));
    let out = std::process::Command::new(exe)
        .args([
            "dataset", "generate", "--count", "3", "--source", "v4l2", "--out",
        ])
        .arg(tmp("gen-v4l2"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not supported yet") && err.contains("ibvsd run --record"),
        "{err}"
    );
    let out = std::process::Command::new(exe)
        .args([
            "dataset", "generate", "--count", "3", "--size", "320by180", "--out",
        ])
        .arg(tmp("gen-size"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(d);
}
