//! Bit-exactness check for renderer optimisations: renders a fixed matrix
//! of scenes, poses and options and prints one FNV-1a hash per frame (and
//! a hash over all of them). Run it before and after a change that must
//! not alter a pixel and diff the outputs:
//!
//! ```text
//! cargo run --release -p ibvs-sim --example render_hashes > before.txt
//! # change the renderer
//! cargo run --release -p ibvs-sim --example render_hashes > after.txt
//! diff before.txt after.txt
//! ```
//!
//! `--quick` renders a smaller matrix.

use std::path::Path;

use ibvs_sim::render::testset;
use ibvs_sim::render::{Intrinsics, Ranges, Renderer, Scene};

#[path = "../tests/support/frames.rs"]
mod frames;
use frames::fnv;

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let mut all = Vec::new();
    let mut line = |name: String, buf: &[u8]| {
        let h = fnv(buf);
        println!("{name} {h:016x}");
        all.extend_from_slice(&h.to_le_bytes());
    };

    // The frozen test set (320 × 180, motion blur subset included).
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("testsets/v1.json");
    let images = testset::load(&spec).expect("test set");
    let step = if quick { 7 } else { 1 };
    for t in images.iter().step_by(step) {
        let k = t.intrinsics.unwrap_or_else(Intrinsics::zed_mini_320x180);
        let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
        testset::render_test_image(t, &mut buf).expect("render");
        line(format!("testset {}", t.id), &buf);
    }

    // A matrix of random scenes and options.
    let odd = Intrinsics {
        width: 333,
        height: 187,
        ..Intrinsics::zed_mini_320x180()
    };
    let sizes = [
        ("320", Intrinsics::zed_mini_320x180()),
        ("720p", Intrinsics::zed_mini_720p()),
        ("odd", odd),
    ];
    let ranges = [
        ("default", Ranges::default()),
        ("clean", Ranges::clean()),
        ("low", Ranges::low_light()),
        ("clutter", Ranges::cluttered()),
        ("shadow_corner", testset::subset_ranges("shadow_corner")),
    ];
    let seeds: u64 = if quick { 3 } else { 8 };
    for (sname, k) in sizes {
        for distorted in [false, true] {
            let mut renderers: Vec<(String, Renderer)> = Vec::new();
            for threads in [1usize, 2, 3] {
                for simd in [true, false] {
                    if k.width > 1000 && !simd && threads == 3 {
                        continue;
                    }
                    let mut r = Renderer::new(k, frames::distortion(distorted)).expect("renderer");
                    r.set_threads(threads);
                    r.set_simd(simd);
                    renderers.push((format!("t{threads}_simd{}", u8::from(simd)), r));
                }
            }
            let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
            for (rname, ranges) in &ranges {
                for seed in 0..seeds {
                    let p = frames::scene(ranges, seed);
                    let (tags, jpeg) = (frames::has_tags(seed), frames::has_jpeg(seed));
                    let scene = Scene::new(&p).expect("scene");
                    for pi in 0..frames::POSES {
                        let pose = frames::pose(&p, seed, pi);
                        let motion = frames::has_motion(seed, pi);
                        let opts = frames::options(seed, pi);
                        for (name, r) in renderers.iter_mut() {
                            // The scalar and 3-thread runs on a subset only (time).
                            if (name.ends_with("simd0") || name.starts_with("t3"))
                                && (pi + seed as usize) % 2 == 1
                            {
                                continue;
                            }
                            r.render(&scene, &pose, &opts, &mut buf).expect("render");
                            line(
                                format!(
                                    "{sname} dist{} {rname} seed{seed} tags{} jpeg{} pose{pi} \
                                     motion{} {name}",
                                    u8::from(distorted),
                                    u8::from(tags),
                                    u8::from(jpeg),
                                    u8::from(motion),
                                ),
                                &buf,
                            );
                        }
                    }
                }
            }
        }
    }
    println!("ALL {:016x}", fnv(&all));
}
