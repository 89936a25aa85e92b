//! Projection consistency: ground truth vs. an independent projection,
//! rendered edges vs. ground truth, and resolution consistency.

use ibvs_sim::render::{
    Distortion, FrameOptions, Intrinsics, Lighting, Motion, Ranges, Renderer, Scene, SceneParams,
    Sensor, TableKind, TableParams, look_at_pose,
};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A scene with uniform table and flat light: only geometry shows.
fn plain_scene(yaw: f64) -> SceneParams {
    let mut p = SceneParams::random(11, &Ranges::clean());
    p.table = TableParams {
        kind: TableKind::Plain,
        color_a: [0.05, 0.05, 0.05],
        color_b: [0.05, 0.05, 0.05],
        feature_scale: 0.05,
        angle: 0.0,
        roughness: 0.0,
        photo: None,
    };
    p.lighting = Lighting {
        ambient: 0.6,
        directional: 0.4,
        azimuth: 0.0,
        color_temp_k: 5500.0,
        hotspot: [0.0, 0.0],
        hotspot_radius: 0.1,
        hotspot_gain: 0.0,
        vignetting: 0.0,
        exposure: 1.0,
    };
    p.sensor = Sensor {
        read_noise: 0.0,
        shot_noise: 0.0,
        jpeg_quality: None,
    };
    p.distractors.clear();
    p.shadow = None;
    let b = p.bag_mut().unwrap();
    b.center = [0.27, 0.0];
    b.yaw = yaw;
    b.length = 0.065;
    b.width = 0.05;
    b.label = None;
    b.tag = None;
    p
}

fn srgb_to_linear(v: u8) -> f64 {
    let s = f64::from(v) / 255.0;
    if s <= 0.04045 {
        s / 12.92
    } else {
        ((s + 0.055) / 1.055).powf(2.4)
    }
}

/// Barrel distortion (k1 −0.12, k2 0.03) on every third image from the
/// second, none on the others: the scan covers both lens paths.
fn every_third_barrel(n: usize) -> Distortion {
    if n % 3 == 1 {
        Distortion {
            k1: -0.12,
            k2: 0.03,
            ..Default::default()
        }
    } else {
        Distortion::default()
    }
}

#[test]
fn ground_truth_matches_independent_projection() {
    let k = Intrinsics::zed_mini_320x180();
    let renderer = Renderer::new(k, Distortion::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for i in 0..100 {
        let p = SceneParams::random(i, &Ranges::default());
        let scene = Scene::new(&p).unwrap();
        let bag = p.bag().unwrap();
        let pose = look_at_pose(
            [bag.center[0], bag.center[1], 0.0],
            rng.random_range(0.12..0.35),
            rng.random_range(0.0..0.8),
            rng.random_range(0.0..std::f64::consts::TAU),
            rng.random_range(-0.5..0.5),
        );
        let gt = renderer.ground_truth(&scene, &pose);
        // Independent: world → camera by the inverse pose, then u = fx X/Z + u0.
        let inv = pose.inverse();
        let mut expected: Vec<[f64; 2]> = bag
            .corners_world()
            .iter()
            .map(|c| {
                let q = inv * Point3::new(c[0], c[1], c[2]);
                [k.fx * q.x / q.z + k.u0, k.fy * q.y / q.z + k.v0]
            })
            .collect();
        for (n, c) in gt.corners.iter().enumerate() {
            let (j, d) = expected
                .iter()
                .enumerate()
                .map(|(j, e)| (j, (e[0] - c[0]).hypot(e[1] - c[1])))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert!(d < 0.05, "scene {i} corner {n}: off by {d} px");
            expected.remove(j);
            let q = inv * Point3::from(gt.corners_world[n]);
            assert!((q.z - gt.depth[n]).abs() < 1e-12);
        }
        // Contract order: corner 1 has the smallest u + v, then clockwise
        // (positive cross product with y down).
        let s: Vec<f64> = gt.corners.iter().map(|c| c[0] + c[1]).collect();
        assert!(
            s[1..].iter().all(|&v| v >= s[0]),
            "scene {i}: corner 1 not min u+v"
        );
        for n in 0..4 {
            let (a, b, c) = (
                gt.corners[n],
                gt.corners[(n + 1) % 4],
                gt.corners[(n + 2) % 4],
            );
            let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
            assert!(cross > 0.0, "scene {i}: not clockwise in the image");
        }
    }
}

/// Subpixel position where a row's linear intensity crosses halfway
/// between the table and bag levels, searching from `from` towards `to`.
fn crossing(row: &[f64], from: usize, to: usize, lo: f64, hi: f64) -> f64 {
    let mid = 0.5 * (lo + hi);
    let step: isize = if to > from { 1 } else { -1 };
    let mut i = from as isize;
    while i != to as isize {
        let (a, b) = (row[i as usize], row[(i + step) as usize]);
        if (a - mid) * (b - mid) <= 0.0 && a != b {
            let t = (mid - a) / (b - a);
            // Pixel centres at i + 0.5.
            return i as f64 + 0.5 + step as f64 * t;
        }
        i += step;
    }
    panic!("no crossing");
}

#[test]
fn rendered_edges_sit_on_the_projected_edges() {
    let k = Intrinsics::zed_mini_720p().scaled(0.5); // 640 × 360
    let mut renderer = Renderer::new(k, Distortion::default()).unwrap();
    let mut worst: f64 = 0.0;
    for (yaw, tilt, roll) in [
        (0.0, 0.0, 0.0),
        (0.12, 0.2, 0.05),
        (-0.2, 0.35, -0.1),
        (0.05, 0.0, 0.3),
    ] {
        let p = plain_scene(yaw);
        let scene = Scene::new(&p).unwrap();
        let pose = look_at_pose([0.27, 0.0, 0.0], 0.2, tilt, std::f64::consts::PI, roll);
        let mut buf = vec![0u8; 3 * 640 * 360];
        let gt = renderer
            .render(&scene, &pose, &FrameOptions::default(), &mut buf)
            .unwrap();
        // Scan rows between the top and bottom corners, away from them.
        let v_top = gt
            .corners
            .iter()
            .map(|c| c[1])
            .fold(f64::MIN, f64::max)
            .min(gt.corners[0][1].max(gt.corners[1][1]));
        let v_bot = gt.corners[2][1].min(gt.corners[3][1]);
        for j in [
            (v_top + 8.0) as usize,
            ((v_top + v_bot) / 2.0) as usize,
            (v_bot - 8.0) as usize,
        ] {
            let v = j as f64 + 0.5;
            let row: Vec<f64> = (0..640)
                .map(|i| srgb_to_linear(buf[3 * (j * 640 + i) + 1]))
                .collect();
            // Left edge: segment corner 4 (BL) → corner 1 (TL); right: 2 → 3.
            let at = |a: [f64; 2], b: [f64; 2]| a[0] + (b[0] - a[0]) * (v - a[1]) / (b[1] - a[1]);
            let (ul, ur) = (
                at(gt.corners[3], gt.corners[0]),
                at(gt.corners[1], gt.corners[2]),
            );
            let c = ((ul + ur) / 2.0) as usize;
            let lo = row[(ul - 15.0) as usize];
            // Bag level: the seal border next to the edge (the crimp varies a few %).
            let hi_l = row[(ul + 3.0) as usize..(ul + 6.0) as usize]
                .iter()
                .sum::<f64>()
                / 3.0;
            let hi_r = row[(ur - 6.0) as usize..(ur - 3.0) as usize]
                .iter()
                .sum::<f64>()
                / 3.0;
            let el = crossing(&row, c, (ul - 15.0) as usize, lo, hi_l);
            let er = crossing(&row, c, (ur + 15.0) as usize, lo, hi_r);
            worst = worst.max((el - ul).abs()).max((er - ur).abs());
            assert!(
                (el - ul).abs() < 0.25,
                "yaw {yaw}: left edge at {el}, projected {ul}"
            );
            assert!(
                (er - ur).abs() < 0.25,
                "yaw {yaw}: right edge at {er}, projected {ur}"
            );
        }
    }
    eprintln!("worst edge offset {worst:.3} px");
}

#[test]
fn downscaled_720p_matches_180p() {
    let p = {
        let mut p = SceneParams::random(21, &Ranges::clean());
        p.sensor = Sensor {
            read_noise: 0.0,
            shot_noise: 0.0,
            jpeg_quality: None,
        };
        p
    };
    let scene = Scene::new(&p).unwrap();
    let bag = p.bag().unwrap();
    let pose = look_at_pose([bag.center[0], bag.center[1], 0.0], 0.22, 0.25, 3.0, 0.1);
    let big_k = Intrinsics::zed_mini_720p();
    let small_k = big_k.scaled(0.25);
    let mut big = vec![0u8; 3 * 1280 * 720];
    let mut small = vec![0u8; 3 * 320 * 180];
    Renderer::new(big_k, Distortion::default())
        .unwrap()
        .render(&scene, &pose, &FrameOptions::default(), &mut big)
        .unwrap();
    let gt = Renderer::new(small_k, Distortion::default())
        .unwrap()
        .render(&scene, &pose, &FrameOptions::default(), &mut small)
        .unwrap();
    assert!(gt.all_in_image());
    // 4 × 4 box average in linear light, back to sRGB levels.
    let mut sum = 0.0;
    for j in 0..180 {
        for i in 0..320 {
            for c in 0..3 {
                let mut acc = 0.0;
                for dy in 0..4 {
                    for dx in 0..4 {
                        acc += srgb_to_linear(big[3 * ((4 * j + dy) * 1280 + 4 * i + dx) + c]);
                    }
                }
                let lin = acc / 16.0;
                let s = if lin <= 0.0031308 {
                    12.92 * lin
                } else {
                    1.055 * lin.powf(1.0 / 2.4) - 0.055
                };
                sum += (s * 255.0 - f64::from(small[3 * (j * 320 + i) + c])).abs();
            }
        }
    }
    let mad = sum / (320.0 * 180.0 * 3.0);
    eprintln!("mean abs diff (downscaled 1280x720 vs 320x180): {mad:.2} levels");
    assert!(mad < 3.0, "mean abs diff {mad}");
}

#[test]
fn distortion_moves_ground_truth_consistently() {
    let k = Intrinsics::zed_mini_320x180();
    let d = Distortion {
        k1: -0.15,
        k2: 0.02,
        p1: 0.001,
        p2: -0.001,
        ..Distortion::default()
    };
    let mut r = Renderer::new(k, d).unwrap();
    let p = plain_scene(0.3);
    let scene = Scene::new(&p).unwrap();
    let pose = look_at_pose([0.27, 0.0, 0.0], 0.15, 0.3, 3.0, 0.0);
    let mut buf = vec![0u8; 3 * 320 * 180];
    let gt = r
        .render(&scene, &pose, &FrameOptions::default(), &mut buf)
        .unwrap();
    // The pixel at each ground-truth corner, pushed 2 px towards the bag's
    // centre, is bag (bright); 2 px away from it is table (dark).
    let cu = gt.corners.iter().map(|c| c[0]).sum::<f64>() / 4.0;
    let cv = gt.corners.iter().map(|c| c[1]).sum::<f64>() / 4.0;
    for c in gt.corners {
        let (du, dv) = (cu - c[0], cv - c[1]);
        let n = du.hypot(dv);
        let px = |s: f64| {
            let (u, v) = ((c[0] + s * du / n) as usize, (c[1] + s * dv / n) as usize);
            buf[3 * (v * 320 + u) + 1]
        };
        assert!(px(3.0) > 150, "inside corner {c:?}: {}", px(3.0));
        assert!(px(-3.0) < 90, "outside corner {c:?}: {}", px(-3.0));
    }
}

#[test]
fn bad_buffer_and_bad_scene_are_errors() {
    let mut r = Renderer::new(Intrinsics::zed_mini_320x180(), Distortion::default()).unwrap();
    let scene = Scene::new(&SceneParams::default_scene()).unwrap();
    let mut small = vec![0u8; 10];
    let e = r
        .render(
            &scene,
            &look_at_pose([0.27, 0.0, 0.0], 0.2, 0.0, 0.0, 0.0),
            &FrameOptions::default(),
            &mut small,
        )
        .unwrap_err();
    assert!(e.to_string().contains("10 bytes"), "{e}");
    let mut p = SceneParams::default_scene();
    p.bag_mut().unwrap().length = -1.0;
    let e = Scene::new(&p).unwrap_err();
    assert!(e.to_string().contains("bag.length"), "{e}");
    let mut k = Intrinsics::zed_mini_320x180();
    k.fx = 0.0;
    assert!(Renderer::new(k, Distortion::default()).is_err());
}

#[test]
fn same_seed_same_image_and_frames_differ_by_noise_only() {
    let p = SceneParams::random(77, &Ranges::default());
    let (a, _) = ibvs_sim::render::render_once(
        &p,
        Intrinsics::zed_mini_320x180(),
        &look_at_pose([0.27, 0.0, 0.0], 0.25, 0.2, 3.0, 0.0),
    )
    .unwrap();
    let (b, _) = ibvs_sim::render::render_once(
        &p,
        Intrinsics::zed_mini_320x180(),
        &look_at_pose([0.27, 0.0, 0.0], 0.25, 0.2, 3.0, 0.0),
    )
    .unwrap();
    assert_eq!(a, b, "reproducible from the seed");
    let scene = Scene::new(&p).unwrap();
    let mut r = Renderer::new(Intrinsics::zed_mini_320x180(), Distortion::default()).unwrap();
    let mut c = vec![0u8; a.len()];
    r.render(
        &scene,
        &look_at_pose([0.27, 0.0, 0.0], 0.25, 0.2, 3.0, 0.0),
        &FrameOptions {
            frame_index: 1,
            motion: None,
        },
        &mut c,
    )
    .unwrap();
    let mad: f64 = a
        .iter()
        .zip(&c)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .sum::<f64>()
        / a.len() as f64;
    assert!(mad > 0.2 && mad < 8.0, "frame noise differs: {mad}");
}

#[test]
fn motion_blur_smears_edges() {
    let p = plain_scene(0.0);
    let scene = Scene::new(&p).unwrap();
    let k = Intrinsics::zed_mini_320x180();
    let mut r = Renderer::new(k, Distortion::default()).unwrap();
    let pose = look_at_pose([0.27, 0.0, 0.0], 0.2, 0.0, std::f64::consts::PI, 0.0);
    let mut sharp = vec![0u8; 3 * 320 * 180];
    let mut blur = sharp.clone();
    r.render(&scene, &pose, &FrameOptions::default(), &mut sharp)
        .unwrap();
    let m = ibvs_sim::render::Motion {
        twist: [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
        exposure_s: 0.02,
    };
    r.render(
        &scene,
        &pose,
        &FrameOptions {
            frame_index: 0,
            motion: Some(m),
        },
        &mut blur,
    )
    .unwrap();
    // Along the middle row, count pixels strictly between the two levels.
    let mid = |b: &[u8]| {
        (0..320)
            .filter(|&i| (100..180).contains(&b[3 * (90 * 320 + i) + 1]))
            .count()
    };
    let (ms, mb) = (mid(&sharp), mid(&blur));
    // 0.2 m/s × 20 ms = 4 mm ≈ 3.4 px at 0.2 m: both edges smear.
    assert!(mb >= ms + 4, "blurred transition pixels {mb} vs sharp {ms}");
}

#[test]
fn a_distractor_on_a_corner_makes_it_invisible() {
    use ibvs_sim::render::{Distractor, DistractorShape, Pattern};
    let mut p = plain_scene(0.0);
    let corner = p.bag().unwrap().corners_world()[0];
    p.distractors.push(Distractor {
        shape: DistractorShape::Disc { radius: 0.01 },
        center: [corner[0], corner[1]],
        yaw: 0.0,
        color: [0.6, 0.1, 0.1],
        color2: [0.6, 0.1, 0.1],
        pattern: Pattern::Solid,
        above_target: true,
        photo: None,
    });
    let scene = Scene::new(&p).unwrap();
    let r = Renderer::new(Intrinsics::zed_mini_320x180(), Distortion::default()).unwrap();
    let gt = r.ground_truth(&scene, &look_at_pose([0.27, 0.0, 0.0], 0.2, 0.1, 3.0, 0.0));
    assert!(gt.all_in_image());
    let hidden: Vec<usize> = (0..4).filter(|&i| !gt.visible[i]).collect();
    assert_eq!(hidden.len(), 1, "{:?}", gt.visible);
    let w = gt.corners_world[hidden[0]];
    assert!((w[0] - corner[0]).abs() < 1e-12 && (w[1] - corner[1]).abs() < 1e-12);
}

/// The SIMD kernels (AVX2, where the CPU has it) must give exactly the
/// scalar path's pixels: sharp, distorted, blurred, tags and tea bags.
#[test]
fn simd_and_scalar_paths_agree_bit_for_bit() {
    use ibvs_sim::render::testset;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let images = testset::load(&root.join("testsets/v1.json")).expect("load spec");
    let k = Intrinsics::zed_mini_320x180();
    let mut checked = 0;
    for (n, t) in images.iter().step_by(37).take(12).enumerate() {
        let scene = Scene::new(&t.scene_params()).expect("scene");
        let dist = every_third_barrel(n);
        let opts = FrameOptions {
            frame_index: n as u64,
            motion: (n % 4 == 2).then_some(Motion {
                twist: [0.04, -0.02, 0.0, 0.1, 0.0, 0.4],
                exposure_s: 0.015,
            }),
        };
        let mut fast = Renderer::new(k, dist).unwrap();
        let mut slow = Renderer::new(k, dist).unwrap();
        slow.set_simd(false);
        let mut a = vec![0u8; 3 * 320 * 180];
        let mut b = a.clone();
        fast.render(&scene, &t.pose(), &opts, &mut a).unwrap();
        slow.render(&scene, &t.pose(), &opts, &mut b).unwrap();
        let diff = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        assert_eq!(diff, 0, "{}: {diff} bytes differ", t.id);
        checked += 1;
    }
    assert!(checked >= 10);
}

/// Threaded rendering splits the rows among threads; every pixel (its
/// noise keyed by its image index, motion blur, distortion, JPEG) must come
/// out exactly as on one thread, for 2 and 3 threads and at both sizes.
#[test]
fn threaded_and_single_threaded_agree_bit_for_bit() {
    use ibvs_sim::render::testset;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let images = testset::load(&root.join("testsets/v1.json")).expect("load spec");
    let mut checked = 0;
    let mut jpeg = 0;
    for (n, t) in images.iter().step_by(41).take(12).enumerate() {
        // Mostly 320 × 180; one 1280 × 720 frame (720 = 90 chunks of 8 rows).
        let k = if n == 5 {
            Intrinsics::zed_mini_720p()
        } else {
            Intrinsics::zed_mini_320x180()
        };
        let mut params = t.scene_params();
        if n % 4 == 3 {
            params.sensor.jpeg_quality = Some(60);
        }
        jpeg += usize::from(params.sensor.jpeg_quality.is_some());
        let scene = Scene::new(&params).expect("scene");
        let dist = every_third_barrel(n);
        let opts = FrameOptions {
            frame_index: 7 + n as u64,
            motion: (n % 2 == 0).then_some(Motion {
                twist: [0.04, -0.02, 0.01, 0.1, -0.05, 0.4],
                exposure_s: 0.015,
            }),
        };
        let len = 3 * k.width as usize * k.height as usize;
        let mut one = Renderer::new(k, dist).unwrap();
        assert_eq!(one.threads(), 1, "single-threaded by default");
        let mut want = vec![0u8; len];
        let gt1 = one.render(&scene, &t.pose(), &opts, &mut want).unwrap();
        for threads in [2, 3] {
            let mut many = Renderer::new(k, dist).unwrap();
            many.set_threads(threads);
            assert_eq!(many.threads(), threads);
            // Twice into a dirty buffer: nothing from the previous frame
            // (or the buffer's old contents) may leak through.
            let mut got = vec![0xA5u8; len];
            for _ in 0..2 {
                let gt = many.render(&scene, &t.pose(), &opts, &mut got).unwrap();
                assert_eq!(gt, gt1, "{}: ground truth", t.id);
                let diff = want.iter().zip(&got).filter(|(x, y)| x != y).count();
                assert_eq!(diff, 0, "{} ({threads} threads): {diff} bytes differ", t.id);
            }
        }
        checked += 1;
    }
    assert!(checked >= 10);
    assert!(jpeg >= 2, "the JPEG stage is covered");
}
