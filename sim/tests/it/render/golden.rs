//! Golden hashes of rendered frames: renderer version 3's exact bytes (which
//! version 4 keeps for every scene without a look) for a
//! few scenes covering the table, the tea bag (string, tag, label), the
//! AprilTag sheet, distractors, lens distortion, motion blur, JPEG, a view
//! above the horizon, the SIMD and scalar paths and the threaded split.
//! A pure speed change must keep every hash; a change that moves a pixel
//! must bump `RENDERER_VERSION` (and re-record these). The example
//! `render_hashes` checks a much larger matrix the same way.

use ibvs_sim::render::{Intrinsics, RENDERER_VERSION, Ranges, Renderer, Scene};

use super::frames;

/// One frame of `examples/render_hashes.rs`'s matrix at 320 × 180.
fn frame(
    ranges: &Ranges,
    seed: u64,
    pi: usize,
    distorted: bool,
    threads: usize,
    simd: bool,
) -> u64 {
    let k = Intrinsics::zed_mini_320x180();
    let p = frames::scene(ranges, seed);
    let scene = Scene::new(&p).expect("scene");
    let mut r = Renderer::new(k, frames::distortion(distorted)).expect("renderer");
    r.set_threads(threads);
    r.set_simd(simd);
    let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
    r.render(
        &scene,
        &frames::pose(&p, seed, pi),
        &frames::options(seed, pi),
        &mut buf,
    )
    .expect("render");
    frames::fnv(&buf)
}

#[test]
fn frames_match_renderer_v3_bytes() {
    // Version 4 only added looks: scenes without one keep v3's bytes.
    assert_eq!(RENDERER_VERSION, 4, "re-record the golden hashes");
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
