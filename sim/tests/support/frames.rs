//! The frame matrix shared by `examples/render_hashes.rs` (thousands of
//! frames, run by hand around a renderer change) and `tests/render_golden.rs`
//! (a few of them, pinned by golden hashes in the suite): one definition of
//! each scene, pose and option, so the two cannot drift apart.
//! Included by `#[path]` from both; not every item is used by each.
#![allow(dead_code)]

use ibvs_sim::render::{Distortion, FrameOptions, Motion, Ranges, SceneParams, look_at_pose};
use nalgebra::Isometry3;

/// FNV-1a over a frame's bytes.
pub fn fnv(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The lens of the `dist1` frames.
pub fn distortion(distorted: bool) -> Distortion {
    if distorted {
        Distortion {
            k1: -0.08,
            k2: 0.02,
            p1: 0.001,
            p2: -0.0007,
            ..Distortion::default()
        }
    } else {
        Distortion::default()
    }
}

/// Scene `seed` of a range family: every fourth has AprilTags
/// (`seed % 4 == 3`), every third is JPEG-compressed (`seed % 3 == 1`).
pub fn scene(ranges: &Ranges, seed: u64) -> SceneParams {
    let mut p = SceneParams::random(seed * 7 + 1, ranges);
    if has_tags(seed) {
        p = p.with_apriltags(0.06, 0.024);
    }
    if has_jpeg(seed) {
        p.sensor.jpeg_quality = Some(40 + 7 * seed as u8);
    }
    p
}

/// Whether [`scene`] puts AprilTags in scene `seed`.
pub fn has_tags(seed: u64) -> bool {
    seed % 4 == 3
}

/// Whether [`scene`] JPEG-compresses scene `seed`.
pub fn has_jpeg(seed: u64) -> bool {
    seed % 3 == 1
}

/// Number of camera poses per scene.
pub const POSES: usize = 4;

/// Pose `pi` (< [`POSES`]) of scene `seed` of `p`.
pub fn pose(p: &SceneParams, seed: u64, pi: usize) -> Isometry3<f64> {
    let center = p.bag().map_or([0.27, 0.0], |b| b.center);
    let s = seed as f64;
    match pi {
        0 => look_at_pose([center[0], center[1], 0.0], 0.22, 0.2, 3.1, 0.1),
        1 => look_at_pose(
            [center[0] + 0.01, center[1] - 0.005, 0.0],
            0.12 + 0.03 * s,
            0.1 * s,
            0.7 * s,
            -0.3 + 0.1 * s,
        ),
        // Steep: part of the image above the horizon.
        2 => look_at_pose([center[0], center[1], 0.0], 0.3, 1.45, 2.0 + s, 0.2),
        // Close up (grain, supersampled bag edges).
        _ => look_at_pose([center[0], center[1] + 0.02, 0.0], 0.07, 0.3, s, 0.0),
    }
}

/// Whether pose `pi` of scene `seed` is motion-blurred.
pub fn has_motion(seed: u64, pi: usize) -> bool {
    (pi + seed as usize).is_multiple_of(3)
}

/// Frame options of pose `pi` of scene `seed`.
pub fn options(seed: u64, pi: usize) -> FrameOptions {
    FrameOptions {
        frame_index: seed * 13 + pi as u64,
        motion: has_motion(seed, pi).then_some(Motion {
            twist: [0.05, -0.02, 0.01, 0.3, -0.2, 0.5],
            exposure_s: 0.02,
        }),
    }
}
