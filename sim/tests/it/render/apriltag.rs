//! AprilTag variant: four tag36h11 tags, ground truth = tag centres.

use ibvs_sim::render::{
    Distortion, FrameOptions, Intrinsics, Ranges, Renderer, Scene, SceneParams, Target,
    look_at_pose, tag36h11_pattern,
};

#[test]
fn tags_render_with_rings_and_centres() {
    let mut p = SceneParams::random(4, &Ranges::clean()).with_apriltags(0.06, 0.024);
    p.distractors.clear();
    p.shadow = None;
    if let Target::AprilTags(t) = &mut p.target {
        t.center = [0.27, 0.0];
        t.yaw = 0.0;
    }
    let k = Intrinsics::zed_mini_720p().scaled(0.5);
    let mut r = Renderer::new(k, Distortion::default()).unwrap();
    let scene = Scene::new(&p).unwrap();
    let pose = look_at_pose([0.27, 0.0, 0.0], 0.2, 0.0, 0.0, 0.0);
    let mut buf = vec![0u8; 3 * 640 * 360];
    let gt = r
        .render(&scene, &pose, &FrameOptions::default(), &mut buf)
        .unwrap();
    let ids = gt.tag_ids.expect("tag ids");
    let mut sorted = ids;
    sorted.sort_unstable();
    assert_eq!(sorted, [0, 1, 2, 3]);
    assert!(gt.all_in_image());
    // Straight down from 0.2 m: one cell (3 mm) is fx·0.003/0.2 ≈ 5.1 px.
    let cell_px = k.fx * 0.003 / 0.2;
    let g = |u: f64, v: f64| buf[3 * (v as usize * 640 + u as usize) + 1];
    for c in gt.corners {
        for (du, dv) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
            let black = g(c[0] + du * 3.5 * cell_px, c[1] + dv * 3.5 * cell_px);
            let white = g(c[0] + du * 4.5 * cell_px, c[1] + dv * 4.5 * cell_px);
            assert!(black < 90, "black ring at {c:?} dir ({du},{dv}): {black}");
            assert!(white > 150, "white ring at {c:?} dir ({du},{dv}): {white}");
        }
    }
    // The data cells carry the code: each tag shows both colours inside.
    for c in gt.corners {
        let mut seen = [false; 2];
        for i in -2..=2 {
            for j in -2..=2 {
                let v = g(
                    c[0] + (i as f64 + 0.0) * cell_px,
                    c[1] + (j as f64 + 0.0) * cell_px,
                );
                seen[usize::from(v > 100)] = true;
            }
        }
        assert!(seen[0] && seen[1], "tag at {c:?} has no code pattern");
    }
    assert!(tag36h11_pattern(0).is_some());
}
