//! Photographs as table tops and on distractors (`PhotoBank`,
//! `SceneParams::add_photos`, `Scene::with_photos`): the rest of a scene is
//! unchanged, the photo's colours reach the table's pixels, a scene naming a
//! photo it cannot get is an error naming the field and the file, and the
//! ground truth does not depend on the textures.

use ibvs_sim::render::{
    Distortion, FrameOptions, Intrinsics, PhotoBank, PhotoMix, PhotoRef, Ranges, RenderError,
    Renderer, Scene, SceneParams, look_at_pose,
};

/// A bank of two flat-colour "photos": pure red and pure blue.
fn bank() -> PhotoBank {
    let mut b = PhotoBank::default();
    let flat = |c: [u8; 3]| image::RgbImage::from_pixel(32, 32, image::Rgb(c));
    b.insert("blue.png".into(), &flat([0, 0, 230])).unwrap();
    b.insert("red.png".into(), &flat([230, 0, 0])).unwrap();
    b
}

fn render(p: &SceneParams, bank: Option<&PhotoBank>) -> (Vec<u8>, [[f64; 2]; 4]) {
    let k = Intrinsics::zed_mini_320x180();
    let c = p.bag().unwrap().center;
    let pose = look_at_pose([c[0], c[1], 0.0], 0.22, 0.2, 3.1, 0.1);
    let mut r = Renderer::new(k, Distortion::default()).unwrap();
    let mut buf = vec![0u8; 3 * 320 * 180];
    let scene = Scene::with_photos(p, bank).unwrap();
    let gt = r
        .render(&scene, &pose, &FrameOptions::default(), &mut buf)
        .unwrap();
    (buf, gt.corners)
}

/// Mean R, G, B over the image's top-left 40 × 20 px (table, far from the bag).
fn corner_mean(buf: &[u8]) -> [f64; 3] {
    let mut m = [0.0; 3];
    for y in 0..20 {
        for x in 0..40 {
            for (ch, v) in m.iter_mut().enumerate() {
                *v += f64::from(buf[3 * (y * 320 + x) + ch]) / 800.0;
            }
        }
    }
    m
}

#[test]
fn add_photos_changes_only_the_photo_fields_and_is_seeded() {
    let names = ["blue.png", "red.png"];
    let mix = PhotoMix {
        table: 1.0,
        distractor: 1.0,
        extra: 2,
        extra_above: 0.0,
    };
    let base = SceneParams::random(11, &Ranges::cluttered());
    let mut a = base.clone();
    a.add_photos(11, &names, &mix);
    let mut b = base.clone();
    b.add_photos(11, &names, &mix);
    assert_eq!(a, b, "the same seed gives the same photos");
    assert!(a.table.photo.is_some());
    assert!(a.distractors.len() >= base.distractors.len());
    for (d, d0) in a.distractors.iter().zip(&base.distractors) {
        assert!(names.contains(&d.photo.as_ref().unwrap().name.as_str()));
        let mut d = d.clone();
        d.photo = None;
        assert_eq!(&d, d0);
    }
    let mut stripped = a.clone();
    stripped.table.photo = None;
    stripped.distractors.truncate(base.distractors.len());
    for d in &mut stripped.distractors {
        d.photo = None;
    }
    assert_eq!(stripped, base, "nothing but photos was added");
    // No names, no change; a zero mix, no change.
    let mut c = base.clone();
    c.add_photos(11, &[], &mix);
    assert_eq!(c, base);
    let none = PhotoMix {
        table: 0.0,
        distractor: 0.0,
        extra: 0,
        extra_above: 0.0,
    };
    c.add_photos(11, &names, &none);
    assert_eq!(c, base);
    // Scene JSON without photo fields still parses (datasets written before).
    let json = serde_json::to_string(&base).unwrap();
    assert!(!json.contains("photo"));
    let parsed = serde_json::from_str::<SceneParams>(&json).unwrap();
    assert!(parsed.table.photo.is_none() && parsed.distractors.iter().all(|d| d.photo.is_none()));
}

#[test]
fn a_photo_table_shows_the_photo_and_keeps_the_ground_truth() {
    let bank = bank();
    let base = SceneParams::random(3, &Ranges::clean());
    let photo = |name: &str| PhotoRef {
        name: name.into(),
        size_m: 0.3,
        tint: [1.0; 3],
    };
    let (plain, gt0) = render(&base, None);
    let mut red = base.clone();
    red.table.photo = Some(photo("red.png"));
    let (r, gt_r) = render(&red, Some(&bank));
    let mut blue = base.clone();
    blue.table.photo = Some(photo("blue.png"));
    let (b, gt_b) = render(&blue, Some(&bank));
    assert_eq!(gt0, gt_r);
    assert_eq!(gt0, gt_b);
    assert_ne!(plain, r);
    let (mr, mb) = (corner_mean(&r), corner_mean(&b));
    assert!(mr[0] > 3.0 * mr[2] && mr[0] > 60.0, "red table {mr:?}");
    assert!(mb[2] > 3.0 * mb[0] && mb[2] > 60.0, "blue table {mb:?}");
    // A photo print on a distractor colours only where the distractor is.
    let mut p = SceneParams::random(5, &Ranges::cluttered());
    let (without, _) = render(&p, None);
    p.distractors[0].photo = Some(photo("blue.png"));
    let (with, _) = render(&p, Some(&bank));
    let changed = without
        .chunks(3)
        .zip(with.chunks(3))
        .filter(|(a, b)| a != b)
        .count();
    assert!(changed < 320 * 180 / 2, "{changed} pixels changed");
}

#[test]
fn a_missing_photo_is_an_error_naming_field_and_file() {
    let mut p = SceneParams::random(5, &Ranges::cluttered());
    p.distractors[1].photo = Some(PhotoRef {
        name: "gone.jpg".into(),
        size_m: 0.0,
        tint: [1.0; 3],
    });
    let e = Scene::new(&p).unwrap_err();
    assert!(
        matches!(&e, RenderError::MissingPhoto { field, name, .. } if field == "distractors[1].photo" && name == "gone.jpg"),
        "{e}"
    );
    assert!(e.to_string().contains("no photo bank given"), "{e}");
    let e = Scene::with_photos(&p, Some(&bank()))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("gone.jpg") && !e.contains("no photo bank"),
        "{e}"
    );
    p.distractors[1].photo = None;
    p.table.photo = Some(PhotoRef {
        name: "red.png".into(),
        size_m: -1.0,
        tint: [1.0; 3],
    });
    let e = Scene::with_photos(&p, Some(&bank()))
        .unwrap_err()
        .to_string();
    assert!(e.contains("table.photo.size_m"), "{e}");
}

#[test]
fn photo_scenes_render_the_same_on_every_path() {
    // The SIMD table kernels and the scalar path, one or two threads, give
    // the same bytes for a photo table (a 1024² texture, twice the
    // procedural one) and photo prints, at both resolutions.
    let bank = bank();
    let mut p = SceneParams::random(8, &Ranges::cluttered());
    p.add_photos(
        8,
        &bank.names(),
        &PhotoMix {
            table: 1.0,
            distractor: 1.0,
            extra: 2,
            extra_above: 0.5,
        },
    );
    let scene = Scene::with_photos(&p, Some(&bank)).unwrap();
    let c = p.bag().unwrap().center;
    let pose = look_at_pose([c[0], c[1], 0.0], 0.2, 0.3, 2.9, 0.2);
    for k in [Intrinsics::zed_mini_320x180(), Intrinsics::zed_mini_720p()] {
        let mut frames = Vec::new();
        for (threads, simd) in [(1, true), (1, false), (2, true)] {
            let mut r = Renderer::new(k, Distortion::default()).unwrap();
            r.set_threads(threads);
            r.set_simd(simd);
            let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
            r.render(&scene, &pose, &FrameOptions::default(), &mut buf)
                .unwrap();
            frames.push(buf);
        }
        assert!(frames[0] == frames[1], "{}: SIMD != scalar", k.width);
        assert!(frames[0] == frames[2], "{}: 2 threads != 1", k.width);
    }
}
