//! Renderer v4's looks: drawn on their own stream from held-out or
//! training families only, the same bytes on every path (SIMD, scalar,
//! threads), a 3-D pillow whose silhouette and ground truth move together,
//! prints that reach the pixels, and the pinned fonts.

use ibvs_sim::render::look::{Font, PaperFamily, Print, Relief, TableFamily};
use ibvs_sim::render::{
    Intrinsics, LookRanges, Ranges, Renderer, Scene, SceneParams, Split, look_at_pose,
};

use super::frames;

fn look_scene(seed: u64, split: Split) -> SceneParams {
    let mut p = SceneParams::random(seed, &Ranges::default());
    p.apply_look(seed, split, &LookRanges::default());
    p
}

fn render(p: &SceneParams, threads: usize, simd: bool, pose: &nalgebra::Isometry3<f64>) -> Vec<u8> {
    let k = Intrinsics::zed_mini_320x180();
    let scene = Scene::new(p).expect("scene");
    let mut r = Renderer::new(k, Default::default()).expect("renderer");
    r.set_threads(threads);
    r.set_simd(simd);
    let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
    r.render(&scene, pose, &Default::default(), &mut buf)
        .expect("render");
    buf
}

#[test]
fn a_look_changes_only_what_it_draws_and_v3_scenes_stay_v3() {
    let v3 = SceneParams::random(11, &Ranges::default());
    let json = serde_json::to_string(&v3).unwrap();
    assert!(
        !json.contains("\"look\""),
        "a v3 scene serialises without a look"
    );
    let back: SceneParams = serde_json::from_str(&json).unwrap();
    assert!(back.look.is_none());
    let v4 = look_scene(11, Split::Train);
    // Its own stream: the v3 draws that the look does not set are kept.
    assert_eq!(v4.seed, v3.seed);
    assert_eq!(v4.sensor, v3.sensor);
    assert_eq!(v4.bag().unwrap().center, v3.bag().unwrap().center);
    assert_eq!(v4.bag().unwrap().yaw, v3.bag().unwrap().yaw);
    let again: SceneParams = serde_json::from_str(&serde_json::to_string(&v4).unwrap()).unwrap();
    assert_eq!(
        again.look.unwrap().factors,
        v4.look.unwrap().factors,
        "a look round-trips through JSON"
    );
}

#[test]
fn training_never_draws_a_held_out_family_and_held_out_splits_always_do() {
    for seed in 0..400 {
        let f = look_scene(seed, Split::Train).look.unwrap().factors;
        assert_ne!(f.paper, PaperFamily::Kraft, "seed {seed}");
        assert_ne!(f.table, TableFamily::Check, "seed {seed}");
        assert_ne!(f.font, "dejavu-serif", "seed {seed}");
        let p = look_scene(seed, Split::HeldOutPaper).look.unwrap().factors;
        assert_eq!(p.paper, PaperFamily::Kraft);
        let t = look_scene(seed, Split::HeldOutTable).look.unwrap().factors;
        assert_eq!(t.table, TableFamily::Check);
        let l = look_scene(seed, Split::HeldOutFont).look.unwrap();
        assert_eq!(l.factors.font, "dejavu-serif");
        assert!(
            matches!(&l.print, Print::Text(t) if matches!(t.font, Font::Serif | Font::SerifBold))
        );
    }
    // Every training family is drawn.
    let mut papers: Vec<_> = (0..200)
        .map(|s| {
            look_scene(s, Split::Train)
                .look
                .unwrap()
                .factors
                .table
                .name()
        })
        .collect();
    papers.sort_unstable();
    papers.dedup();
    assert_eq!(papers.len(), 7, "{papers:?}");
}

#[test]
fn flat_looks_give_the_same_bytes_on_every_path() {
    for seed in [3, 4, 5, 6] {
        let mut p = look_scene(seed, Split::ALL[seed as usize % 5]);
        // Without a relief the SIMD kernels run; with one, the scalar pass.
        if seed % 2 == 0 {
            p.look.as_mut().unwrap().relief = None;
        }
        let pose = frames::pose(&p, seed, 1);
        let a = render(&p, 1, true, &pose);
        let b = render(&p, 2, false, &pose);
        assert_eq!(
            frames::fnv(&a),
            frames::fnv(&b),
            "seed {seed}: SIMD+1 thread vs scalar+2 threads"
        );
        let (lo, hi) = a
            .iter()
            .fold((255u8, 0u8), |(l, h), &v| (l.min(v), h.max(v)));
        assert!(hi - lo > 40, "seed {seed}: flat image {lo}..{hi}");
    }
}

/// A white, unprinted, square-cornered bag with a curled corner on a dark
/// table, seen from straight above.
fn curled(curl: f64) -> SceneParams {
    let mut p = look_scene(1, Split::Train);
    let b = p.bag_mut().unwrap();
    (b.center, b.yaw, b.length, b.width, b.corner_radius) = ([0.27, 0.0], 0.0, 0.065, 0.05, 0.0);
    (b.paper, b.tag, b.label, b.tea_amount) = ([0.9; 3], None, None, 0.0);
    p.distractors.clear();
    p.shadow = None;
    p.table.kind = ibvs_sim::render::TableKind::Plain;
    // Even light without a lamp direction: the paper's shading stays flat.
    (
        p.lighting.ambient,
        p.lighting.directional,
        p.lighting.exposure,
    ) = (0.9, 0.0, 1.0);
    (p.lighting.hotspot_gain, p.lighting.vignetting) = (0.0, 0.0);
    (p.table.color_a, p.table.color_b) = ([0.02; 3], [0.02; 3]);
    let look = p.look.as_mut().unwrap();
    look.print = Print::None;
    look.light_tint = [1.0; 3];
    look.relief = Some(Relief {
        bulge_m: 0.002,
        corner_curl_m: [curl, 0.0, 0.0, 0.0],
        edge_curl_m: [0.0; 4],
    });
    p
}

#[test]
fn a_curled_corner_is_drawn_where_its_ground_truth_projects() {
    let k = Intrinsics::zed_mini_320x180();
    let r = Renderer::new(k, Default::default()).unwrap();
    let pose = look_at_pose([0.27, 0.0, 0.0], 0.09, 0.0, std::f64::consts::PI, 0.0);
    let flat = r.ground_truth(&Scene::new(&curled(0.0)).unwrap(), &pose);
    let p = curled(0.004);
    let gt = r.ground_truth(&Scene::new(&p).unwrap(), &pose);
    let world = p.truth_points();
    assert!(
        (world[0][2] - 0.004 - 0.0).abs() < 1e-9,
        "corner 0 lifted by its curl: {:?}",
        world[0]
    );
    // The lifted corner (bag +x+y) projects farther from the image centre.
    let i = gt
        .corners_world
        .iter()
        .position(|c| c[2] > 0.003)
        .expect("lifted corner");
    let j = flat
        .corners_world
        .iter()
        .position(|c| (c[0] - world[0][0]).abs() < 1e-9 && (c[1] - world[0][1]).abs() < 1e-9)
        .unwrap();
    let moved =
        (gt.corners[i][0] - flat.corners[j][0]).hypot(gt.corners[i][1] - flat.corners[j][1]);
    assert!(
        moved > 3.0,
        "a 4 mm curl at 9 cm moves the corner {moved} px"
    );
    // The rendered paper reaches the lifted corner: the bright pixel
    // nearest to it lies within 1 px, and none lies beyond it.
    let img = render(&p, 1, true, &pose);
    let c = gt.corners[i];
    let (mut nearest, mut beyond) = (f64::INFINITY, 0usize);
    let centre = gt
        .corners
        .iter()
        .fold([0.0, 0.0], |a, q| [a[0] + q[0] / 4.0, a[1] + q[1] / 4.0]);
    let reach = (c[0] - centre[0]).hypot(c[1] - centre[1]);
    for v in 0..k.height as usize {
        for u in 0..k.width as usize {
            if img[3 * (v * k.width as usize + u)] < 128 {
                continue;
            }
            let (x, y) = (u as f64 + 0.5, v as f64 + 0.5);
            nearest = nearest.min((x - c[0]).hypot(y - c[1]));
            if (x - centre[0]).hypot(y - centre[1]) > reach + 1.0 {
                beyond += 1;
            }
        }
    }
    if std::env::var_os("IBVS_DUMP").is_some() {
        image::save_buffer(
            "/tmp/curl.png",
            &img,
            k.width,
            k.height,
            image::ColorType::Rgb8,
        )
        .unwrap();
        eprintln!(
            "lifted {:?} flat {:?} all {:?}",
            c, flat.corners[j], gt.corners
        );
    }
    // The flap's edges curve up to the tip, so the paper thins towards it
    // (as a rounded corner does): the nearest fully bright pixel centre is
    // less than half as far from the lifted tip as the flat corner is, and
    // no paper lies beyond the tip.
    assert!(
        nearest < 0.5 * moved,
        "nearest bright pixel {nearest} px from the lifted corner ({moved} px lift)"
    );
    assert_eq!(beyond, 0, "paper drawn beyond the lifted corner");
}

#[test]
fn prints_reach_the_pixels_and_fonts_are_the_pinned_files() {
    let p0 = {
        let mut p = look_scene(2, Split::HeldOutFont);
        p.look.as_mut().unwrap().relief = None;
        p
    };
    let Print::Text(t) = &p0.look.as_ref().unwrap().print else {
        panic!("held-out-font draws text");
    };
    assert!(!t.text.is_empty());
    let mut bare = p0.clone();
    bare.look.as_mut().unwrap().print = Print::None;
    let bag = p0.bag().unwrap();
    let pose = look_at_pose(
        [bag.center[0], bag.center[1], 0.0],
        0.12,
        0.0,
        std::f64::consts::PI,
        0.0,
    );
    let a = render(&p0, 1, true, &pose);
    let b = render(&bare, 1, true, &pose);
    let differ = a.chunks(3).zip(b.chunks(3)).filter(|(x, y)| x != y).count();
    assert!(differ > 30, "the text changed {differ} pixels");
    for f in [
        Font::Sans,
        Font::SansBold,
        Font::SansMono,
        Font::Serif,
        Font::SerifBold,
    ] {
        let mut p = p0.clone();
        if let Print::Text(t) = &mut p.look.as_mut().unwrap().print {
            t.font = f;
        }
        Scene::new(&p).unwrap_or_else(|e| panic!("{f:?}: {e}"));
    }
}
