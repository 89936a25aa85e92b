//! Tool (run with `--ignored --nocapture`): per-frame thread CPU time and an
//! image digest for the benchmark scenes, to check speed-ups that must not
//! change pixels (compare digests before and after).

use ibvs_sim::render::{
    Distortion, FrameOptions, Intrinsics, Motion, Ranges, Renderer, Scene, SceneParams,
    look_at_pose, testset,
};

fn thread_cpu() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn digest(buf: &[u8]) -> u64 {
    buf.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

#[test]
#[ignore = "tool: prints timings and digests"]
fn probe() {
    let p = SceneParams::random(5, &Ranges::default());
    let scene = Scene::new(&p).expect("scene");
    let bag = p.bag().expect("bag").center;
    let pose = look_at_pose([bag[0], bag[1], 0.0], 0.22, 0.2, 3.1, 0.1);
    // PROBE_QUICK: a few 320 × 180 frames only (for callgrind).
    let quick = std::env::var_os("PROBE_QUICK").is_some();
    let sizes = if quick {
        vec![Intrinsics::zed_mini_320x180()]
    } else {
        vec![Intrinsics::zed_mini_320x180(), Intrinsics::zed_mini_720p()]
    };
    for k in sizes {
        for dist in [
            Distortion::default(),
            Distortion {
                k1: -0.1,
                k2: 0.02,
                ..Default::default()
            },
        ] {
            let mut r = Renderer::new(k, dist).expect("renderer");
            let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
            let frames = if quick {
                3
            } else if k.width > 400 {
                6
            } else {
                40
            };
            let mut times = Vec::new();
            for i in 0..frames {
                let opts = FrameOptions {
                    frame_index: i,
                    motion: None,
                };
                let t0 = thread_cpu();
                r.render(&scene, &pose, &opts, &mut buf).expect("render");
                times.push(thread_cpu() - t0);
            }
            times.sort_by(f64::total_cmp);
            let d0 = digest(&buf);
            let opts = FrameOptions {
                frame_index: 3,
                motion: Some(Motion {
                    twist: [0.05, 0.0, 0.0, 0.0, 0.0, 0.3],
                    exposure_s: 0.02,
                }),
            };
            r.render(&scene, &pose, &opts, &mut buf).expect("render");
            println!(
                "{}x{} k1={} median cpu {:.3} ms digest {d0:016x} blur {:016x}",
                k.width,
                k.height,
                dist.k1,
                times[times.len() / 2] * 1e3,
                digest(&buf)
            );
        }
    }
    if quick {
        return;
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let images = testset::load(&root.join("testsets/v1.json")).expect("load spec");
    let mut buf = vec![0u8; 3 * 320 * 180];
    let mut h = 0u64;
    for t in images.iter().step_by(10) {
        testset::render_test_image(t, &mut buf).expect("render");
        h = h.rotate_left(7) ^ digest(&buf);
    }
    println!("testset digest {h:016x}");
}
