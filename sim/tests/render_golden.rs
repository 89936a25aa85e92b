//! Golden hashes of rendered frames: renderer version 3's exact bytes for a
//! few scenes covering the table, the tea bag (string, tag, label), the
//! AprilTag sheet, distractors, lens distortion, motion blur, JPEG, a view
//! above the horizon, the SIMD and scalar paths and the threaded split.
//! A pure speed change must keep every hash; a change that moves a pixel
//! must bump `RENDERER_VERSION` (and re-record these). The example
//! `render_hashes` checks a much larger matrix the same way.

use ibvs_sim::render::{
    Distortion, FrameOptions, Intrinsics, Motion, RENDERER_VERSION, Ranges, Renderer, Scene,
    SceneParams, look_at_pose,
};

fn fnv(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// One frame as `examples/render_hashes.rs` builds it (same parameters).
fn frame(
    ranges: &Ranges,
    seed: u64,
    pi: usize,
    distorted: bool,
    threads: usize,
    simd: bool,
) -> u64 {
    let k = Intrinsics::zed_mini_320x180();
    let dist = if distorted {
        Distortion {
            k1: -0.08,
            k2: 0.02,
            p1: 0.001,
            p2: -0.0007,
            ..Distortion::default()
        }
    } else {
        Distortion::default()
    };
    let mut p = SceneParams::random(seed * 7 + 1, ranges);
    if seed % 4 == 3 {
        p = p.with_apriltags(0.06, 0.024);
    }
    if seed % 3 == 1 {
        p.sensor.jpeg_quality = Some(40 + 7 * seed as u8);
    }
    let center = p.bag().map_or([0.27, 0.0], |b| b.center);
    let scene = Scene::new(&p).expect("scene");
    let s = seed as f64;
    let pose = match pi {
        0 => look_at_pose([center[0], center[1], 0.0], 0.22, 0.2, 3.1, 0.1),
        1 => look_at_pose(
            [center[0] + 0.01, center[1] - 0.005, 0.0],
            0.12 + 0.03 * s,
            0.1 * s,
            0.7 * s,
            -0.3 + 0.1 * s,
        ),
        2 => look_at_pose([center[0], center[1], 0.0], 0.3, 1.45, 2.0 + s, 0.2),
        _ => look_at_pose([center[0], center[1] + 0.02, 0.0], 0.07, 0.3, s, 0.0),
    };
    let motion = (pi + seed as usize).is_multiple_of(3);
    let opts = FrameOptions {
        frame_index: seed * 13 + pi as u64,
        motion: motion.then_some(Motion {
            twist: [0.05, -0.02, 0.01, 0.3, -0.2, 0.5],
            exposure_s: 0.02,
        }),
    };
    let mut r = Renderer::new(k, dist).expect("renderer");
    r.set_threads(threads);
    r.set_simd(simd);
    let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
    r.render(&scene, &pose, &opts, &mut buf).expect("render");
    fnv(&buf)
}

#[test]
fn frames_match_renderer_v3_bytes() {
    assert_eq!(RENDERER_VERSION, 3, "re-record the golden hashes");
    // (ranges, seed, pose, distorted, hash)
    let cases: [(Ranges, u64, usize, bool, u64); 6] = [
        // JPEG, bag with string and tag.
        (Ranges::default(), 1, 1, false, 0xc585_1924_964b_dbde),
        // Above the horizon, motion blur, JPEG.
        (Ranges::default(), 1, 2, false, 0x0576_9991_8ea1_c21e),
        // Motion blur.
        (Ranges::clean(), 2, 1, false, 0xc73a_8176_b446_a0df),
        // AprilTags, low light, motion blur.
        (Ranges::low_light(), 3, 0, false, 0xe0d1_b857_1c35_03d5),
        // AprilTags through a distorting lens.
        (Ranges::default(), 3, 1, true, 0x40ac_792d_e67e_8a1b),
        // Distractors, distortion.
        (Ranges::cluttered(), 2, 2, true, 0x4abb_6c64_fb28_491a),
    ];
    for (i, (ranges, seed, pose, distorted, want)) in cases.iter().enumerate() {
        for (threads, simd) in [(1, true), (2, false)] {
            let got = frame(ranges, *seed, *pose, *distorted, threads, simd);
            assert_eq!(
                got, *want,
                "case {i} (threads {threads}, simd {simd}): {got:016x} != {want:016x}"
            );
        }
    }
}
