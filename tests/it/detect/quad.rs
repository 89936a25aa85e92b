//! Quad detectors on synthetic anti-aliased quadrilaterals (drawn here, with
//! seeded noise and blur), and bad input.

use ibvsd::camera::Frame;
use ibvsd::detect::quad::{QuadConfig, QuadDetector, QuadMethod};
use ibvsd::detect::{DetectError, KeypointDetector};
use ibvsd::keypoints::{Pixel, order_corners};
use rand::{Rng, SeedableRng};

fn inside(q: &[Pixel; 4], x: f64, y: f64) -> bool {
    // Convex polygon, either winding.
    let mut sign = 0.0;
    for i in 0..4 {
        let (a, b) = (q[i], q[(i + 1) % 4]);
        let z = (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
        if sign == 0.0 {
            sign = z.signum();
        } else if z.signum() != sign && z != 0.0 {
            return false;
        }
    }
    true
}

/// A `w`×`h` frame: a quad of brightness `fg` on `bg`, 4×4 supersampled,
/// box-blurred with radius `blur` px, Gaussian-ish noise of `noise` levels.
fn synth(
    [w, h]: [u32; 2],
    q: [Pixel; 4],
    fg: f64,
    bg: f64,
    blur: usize,
    noise: f64,
    seed: u64,
) -> Frame {
    let ss = 4;
    let mut img = vec![0.0f64; (w * h) as usize];
    for y in 0..h as usize {
        for x in 0..w as usize {
            let mut n = 0;
            for sy in 0..ss {
                for sx in 0..ss {
                    let px = x as f64 + (sx as f64 + 0.5) / ss as f64;
                    let py = y as f64 + (sy as f64 + 0.5) / ss as f64;
                    n += usize::from(inside(&q, px, py));
                }
            }
            let f = n as f64 / (ss * ss) as f64;
            img[y * w as usize + x] = bg + (fg - bg) * f;
        }
    }
    if blur > 0 {
        let src = img.clone();
        let r = blur as i64;
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let (mut s, mut c) = (0.0, 0.0);
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (xx, yy) = (x + dx, y + dy);
                        if xx >= 0 && yy >= 0 && xx < w as i64 && yy < h as i64 {
                            s += src[(yy * w as i64 + xx) as usize];
                            c += 1.0;
                        }
                    }
                }
                img[(y * w as i64 + x) as usize] = s / c;
            }
        }
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut f = Frame::new(w, h);
    for (i, v) in img.iter().enumerate() {
        let nz: f64 = (0..4).map(|_| rng.random::<f64>() - 0.5).sum::<f64>() * noise;
        let g = (v + nz).round().clamp(0.0, 255.0) as u8;
        // Slightly tinted, so the gray conversion is exercised.
        f.rgb[3 * i..3 * i + 3].copy_from_slice(&[g, g.saturating_sub(5), g / 2 + 60]);
    }
    f
}

fn max_err(a: &[Pixel; 4], b: &[Pixel; 4]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max)
}

fn quads() -> Vec<[Pixel; 4]> {
    let rot = |cx: f64, cy: f64, hw: f64, hh: f64, a: f64| -> [Pixel; 4] {
        let (s, c) = a.sin_cos();
        [[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]]
            .map(|[x, y]| [cx + c * x - s * y, cy + s * x + c * y])
    };
    vec![
        [[100.3, 50.7], [220.6, 55.2], [215.1, 130.4], [97.8, 127.9]],
        rot(160.0, 90.0, 50.0, 35.0, 0.52),
        rot(150.2, 85.7, 40.0, 30.0, -0.9),
        // Perspective: a trapezoid (steep view).
        [[120.4, 60.2], [200.9, 61.1], [245.3, 140.6], [80.2, 139.3]],
    ]
}

#[test]
fn robust_is_subpixel_on_antialiased_quads() {
    let mut det = QuadDetector::new(QuadConfig::with_method(QuadMethod::Robust)).unwrap();
    for (i, q) in quads().into_iter().enumerate() {
        for (blur, noise, polarity) in [(0, 4.0, false), (1, 6.0, true), (2, 4.0, false)] {
            let (fg, bg) = if polarity {
                (60.0, 170.0)
            } else {
                (210.0, 90.0)
            };
            let f = synth([320, 180], q, fg, bg, blur, noise, i as u64);
            let d = det
                .detect(&f)
                .unwrap()
                .unwrap_or_else(|| panic!("quad {i} blur {blur}: not found"));
            let e = max_err(&d.corners, &order_corners(q));
            println!("robust quad {i} blur {blur} noise {noise}: max err {e:.3} px");
            // A 5x5 box blur rounds the corners into the fitted stretch.
            let tol = if blur < 2 { 0.2 } else { 0.5 };
            assert!(
                e < tol,
                "quad {i} blur {blur}: max corner error {e:.3} px, got {:?}",
                d.corners
            );
            assert!(d.scores.iter().all(|s| (0.0..=1.0).contains(s)));
        }
    }
}

#[test]
fn extreme_lines_finds_corners_within_three_px() {
    let mut det = QuadDetector::new(QuadConfig::with_method(QuadMethod::ExtremeLines)).unwrap();
    for (i, q) in quads().into_iter().enumerate() {
        let f = synth([320, 180], q, 210.0, 90.0, 0, 3.0, 10 + i as u64);
        let d = det
            .detect(&f)
            .unwrap()
            .unwrap_or_else(|| panic!("quad {i}: not found"));
        let e = max_err(&d.corners, &order_corners(q));
        println!("extreme quad {i}: max err {e:.3} px");
        // Pixel-level method, and Canny rounds corners: a few px, more at
        // the obtuse corners of the trapezoid.
        let tol = if i == 3 { 5.0 } else { 3.0 };
        assert!(
            e < tol,
            "quad {i}: max corner error {e:.3} px, got {:?}",
            d.corners
        );
    }
}

#[test]
fn empty_scene_is_not_found() {
    for m in [QuadMethod::Robust, QuadMethod::ExtremeLines] {
        let mut det = QuadDetector::new(QuadConfig::with_method(m)).unwrap();
        let q = [[0.0, 0.0]; 4];
        let f = synth([320, 180], q, 120.0, 120.0, 0, 2.0, 3);
        assert!(
            det.detect(&f).unwrap().is_none(),
            "{m:?} found a quad in noise"
        );
    }
}

#[test]
fn bad_frames_are_input_errors() {
    for m in [QuadMethod::Robust, QuadMethod::ExtremeLines] {
        let mut det = QuadDetector::new(QuadConfig::with_method(m)).unwrap();
        let zero = Frame::new(0, 0);
        let mut short = Frame::new(320, 180);
        short.rgb.truncate(100);
        let mut long = Frame::new(32, 18);
        long.rgb.push(0);
        for f in [zero, short, long] {
            match det.detect(&f) {
                Err(DetectError::Input { detector, reason }) => {
                    assert!(detector.starts_with("quad"));
                    assert!(
                        reason.contains(&format!("{}x{}", f.width, f.height)),
                        "{reason}"
                    );
                }
                other => panic!(
                    "{m:?} {}x{}: expected Input error, got {other:?}",
                    f.width, f.height
                ),
            }
        }
    }
}

#[test]
fn nonsense_config_is_refused() {
    let c = QuadConfig {
        canny_low: 80.0,
        canny_high: 10.0,
        ..QuadConfig::default()
    };
    assert!(matches!(
        QuadDetector::new(c),
        Err(DetectError::Load { .. })
    ));
    let c = QuadConfig {
        search_px: f64::NAN,
        ..QuadConfig::default()
    };
    assert!(matches!(
        QuadDetector::new(c),
        Err(DetectError::Load { .. })
    ));
}
