//! AprilTag detector on a synthetic four-tag scene drawn here from the
//! library's own tag36h11 bit patterns (`apriltag_to_image`), supersampled,
//! with sub-pixel tag centres.

use ibvsd::camera::Frame;
use ibvsd::detect::apriltag::{AprilTagConfig, AprilTagDetector};
use ibvsd::detect::{DetectError, KeypointDetector};
use ibvsd::keypoints::{Pixel, order_corners};

/// The tag's pixel pattern, `total_width`² cells (white border included),
/// true = black.
fn tag_cells(id: u32) -> (usize, Vec<bool>) {
    // SAFETY: plain C calls; the family and image are freed below, and the
    // image is read within its width × height (rows `stride` apart).
    unsafe {
        let fam = apriltag_sys::tag36h11_create();
        let im = apriltag_sys::apriltag_to_image(fam, id as i32);
        let (w, h, s) = (
            (*im).width as usize,
            (*im).height as usize,
            (*im).stride as usize,
        );
        assert_eq!(w, h);
        let buf = std::slice::from_raw_parts((*im).buf, s * h);
        let cells = (0..h)
            .flat_map(|y| (0..w).map(move |x| (y, x)))
            .map(|(y, x)| buf[y * s + x] < 128)
            .collect();
        apriltag_sys::image_u8_destroy(im);
        apriltag_sys::tag36h11_destroy(fam);
        (w, cells)
    }
}

/// Tags (id, centre, cell size px, rotation rad) on a light background.
fn scene(w: u32, h: u32, tags: &[(u32, Pixel, f64, f64)]) -> Frame {
    let pats: Vec<(usize, Vec<bool>)> = tags.iter().map(|t| tag_cells(t.0)).collect();
    let ss = 6;
    let mut f = Frame::new(w, h);
    for y in 0..h as usize {
        for x in 0..w as usize {
            let mut dark = 0usize;
            for sy in 0..ss {
                for sx in 0..ss {
                    let px = x as f64 + (sx as f64 + 0.5) / ss as f64;
                    let py = y as f64 + (sy as f64 + 0.5) / ss as f64;
                    for ((_, c, cell, rot), (n, cells)) in tags.iter().zip(&pats) {
                        let (s, co) = rot.sin_cos();
                        let (dx, dy) = (px - c[0], py - c[1]);
                        // Tag coordinates in cells, origin at the tag's top-left.
                        let u = (co * dx + s * dy) / cell + *n as f64 / 2.0;
                        let v = (-s * dx + co * dy) / cell + *n as f64 / 2.0;
                        if u >= 0.0
                            && v >= 0.0
                            && u < *n as f64
                            && v < *n as f64
                            && cells[v as usize * n + u as usize]
                        {
                            dark += 1;
                        }
                    }
                }
            }
            let g = 220.0 - 190.0 * dark as f64 / (ss * ss) as f64;
            let g = g.round() as u8;
            f.rgb[3 * (y * w as usize + x)..][..3].copy_from_slice(&[g, g, g]);
        }
    }
    f
}

fn four_tags() -> Vec<(u32, Pixel, f64, f64)> {
    vec![
        (2, [240.7, 48.2], 3.3, -0.08),
        (0, [80.3, 50.6], 3.1, 0.1),
        (3, [78.9, 128.4], 3.2, 0.05),
        (1, [238.15, 130.9], 3.4, -0.2),
    ]
}

#[test]
fn centres_within_a_pixel_on_synthetic_four_tag_scene() {
    let tags = four_tags();
    let f = scene(320, 180, &tags);
    let mut det = AprilTagDetector::new(AprilTagConfig::default()).unwrap();
    let all = det.detect_all(&f).unwrap();
    for (id, c, m) in &all {
        let truth = tags.iter().find(|t| t.0 == *id).unwrap().1;
        println!("tag {id}: centre {c:?} truth {truth:?} margin {m:.1}");
    }
    let d = det.detect(&f).unwrap().expect("four tags found");
    let truth = order_corners([tags[0].1, tags[1].1, tags[2].1, tags[3].1]);
    for (got, want) in d.corners.iter().zip(&truth) {
        let e = (got[0] - want[0]).hypot(got[1] - want[1]);
        assert!(e < 0.25, "centre {got:?} vs {want:?}: {e:.3} px");
    }
    // Contract order, whatever the ids: TL is tag 0 here, BR is tag 1.
    assert!((d.corners[0][0] - 80.3).abs() < 0.5 && (d.corners[2][0] - 238.15).abs() < 0.5);
}

#[test]
fn three_tags_or_wrong_ids_are_not_found() {
    let tags = four_tags();
    let f = scene(320, 180, &tags[..3]);
    let mut det = AprilTagDetector::new(AprilTagConfig::default()).unwrap();
    assert!(det.detect(&f).unwrap().is_none());
    let f = scene(320, 180, &tags);
    let cfg = AprilTagConfig {
        ids: [0, 1, 2, 7],
        ..AprilTagConfig::default()
    };
    let mut det = AprilTagDetector::new(cfg).unwrap();
    assert!(
        det.detect(&f).unwrap().is_none(),
        "id 7 is not in the scene"
    );
}

#[test]
fn bad_frames_and_configs_are_errors() {
    let mut det = AprilTagDetector::new(AprilTagConfig::default()).unwrap();
    let mut short = Frame::new(64, 48);
    short.rgb.pop();
    for f in [Frame::new(0, 0), short] {
        assert!(
            matches!(det.detect(&f), Err(DetectError::Input { .. })),
            "{}x{}",
            f.width,
            f.height
        );
    }
    for ids in [[0, 1, 2, 2], [0, 1, 2, 600]] {
        let cfg = AprilTagConfig {
            ids,
            ..AprilTagConfig::default()
        };
        assert!(
            matches!(AprilTagDetector::new(cfg), Err(DetectError::Load { .. })),
            "{ids:?}"
        );
    }
}

/// The renderer's four-tag variant (table, lighting, noise, perspective):
/// centres within 1 px of its ground truth.
#[test]
fn centres_within_a_pixel_on_rendered_four_tag_scenes() {
    use ibvs_sim::render::{Intrinsics, Ranges, SceneParams, Target, look_at_pose, render_once};
    let k = Intrinsics::zed_mini_320x180();
    let mut det = AprilTagDetector::new(AprilTagConfig::default()).unwrap();
    let mut worst = 0.0f64;
    for (seed, tilt, roll) in [
        (1u64, 0.0, 0.0),
        (2, 0.2, 0.3),
        (3, 0.35, -0.5),
        (4, 0.1, 1.2),
    ] {
        let scene = SceneParams::random(seed, &Ranges::clean()).with_apriltags(0.05, 0.02);
        let Target::AprilTags(t) = &scene.target else {
            unreachable!()
        };
        let aim = [t.center[0], t.center[1], 0.0];
        let pose = look_at_pose(aim, 0.18, tilt, std::f64::consts::PI, roll);
        let (rgb, gt) = render_once(&scene, k, &pose).unwrap();
        assert!(gt.all_in_image(), "seed {seed}: {:?}", gt.corners);
        let f = Frame {
            width: k.width,
            height: k.height,
            rgb,
            ..Frame::default()
        };
        let d = det
            .detect(&f)
            .unwrap()
            .unwrap_or_else(|| panic!("seed {seed}: tags not found"));
        for (got, want) in d.corners.iter().zip(&gt.corners) {
            let e = (got[0] - want[0]).hypot(got[1] - want[1]);
            worst = worst.max(e);
            assert!(
                e < 1.0,
                "seed {seed}: centre {got:?} vs {want:?}: {e:.3} px"
            );
        }
    }
    println!("rendered four-tag scenes: worst centre error {worst:.3} px");
}
