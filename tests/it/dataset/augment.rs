//! `ibvsd dataset augment`: exact pixel transforms, labels that follow the
//! pixels, DESIGN.md's relabelling and ordering rule, splits carried over.

use crate::common::dataset::{dataset, ibvsd, tmp};
use ibvsd::camera::Frame;
use ibvsd::dataset::augment::{TRANSFORMS, Transform, augment};
use ibvsd::dataset::format;
use ibvsd::dataset::split::{SplitOptions, split};
use ibvsd::detect::KeypointDetector;
use ibvsd::detect::quad::{QuadConfig, QuadDetector};
use ibvsd::keypoints::order_corners;

#[test]
fn flips_are_involutions_and_permutations_match_design() {
    let (w, h) = (7u32, 5u32);
    let rgb: Vec<u8> = (0..3 * w * h).map(|i| (i * 37 % 251) as u8).collect();
    for t in TRANSFORMS {
        assert_eq!(t.image(w, h, &t.image(w, h, &rgb)), rgb, "{t:?} twice");
    }
    // rot180 = hflip ∘ vflip, pixel for pixel.
    let hv = Transform::HFlip.image(w, h, &Transform::VFlip.image(w, h, &rgb));
    assert_eq!(Transform::Rot180.image(w, h, &rgb), hv);
    // Pixel (x, y) of the hflip is pixel (W-1-x, y) of the original.
    let hf = Transform::HFlip.image(w, h, &rgb);
    for y in 0..h as usize {
        for x in 0..w as usize {
            let (a, b) = (
                3 * (y * w as usize + x),
                3 * (y * w as usize + (w as usize - 1 - x)),
            );
            assert_eq!(hf[a..a + 3], rgb[b..b + 3]);
        }
    }
    // A bag with sides along the axes: DESIGN's permutations, exactly.
    let c = [[0.2, 0.3], [0.6, 0.28], [0.62, 0.7], [0.18, 0.72]];
    let expect = [
        (Transform::HFlip, [2, 1, 4, 3]),
        (Transform::VFlip, [4, 3, 2, 1]),
        (Transform::Rot180, [3, 4, 1, 2]),
    ];
    for (t, one_based) in expect {
        let (new, order) = t.corners(&c, 100, 100);
        assert_eq!(order, one_based.map(|k| k - 1), "{t:?}");
        for j in 0..4 {
            let old = c[one_based[j] - 1];
            assert_eq!(new[j], t.point(old));
        }
        // Twice = identity (up to the rounding of 1 − (1 − x)).
        let back = t.corners(&new, 100, 100).0;
        for j in 0..4 {
            for a in 0..2 {
                assert!((back[j][a] - c[j][a]).abs() < 1e-15);
            }
        }
    }
}

#[test]
fn augmented_dataset_labels_follow_pixels_and_splits_carry_over() {
    let src = dataset("aug-src", 8, 2, 21);
    split(
        &src,
        &SplitOptions {
            test: 0.25,
            folds: 2,
            seed: 0,
        },
    )
    .unwrap();
    let out = tmp("aug-out");
    let s = augment(&src, &out, 2, &|_| {}).unwrap();
    assert_eq!((s.sources, s.images), (8, 32));
    let labels = format::read_labels(&src.join("labels.csv")).unwrap();
    let frames = format::read_frames(&src.join("frames.csv")).unwrap();
    let alabels = format::read_labels(&out.join("labels.csv")).unwrap();
    let aframes = format::read_frames(&out.join("frames.csv")).unwrap();
    let meta = format::read_meta(&out.join("meta.json")).unwrap();
    assert_eq!(meta.count, 32);
    assert!(meta.augmented.is_some());
    let aug = aframes.column("augment").unwrap();
    let vis = aframes.column("visible1").unwrap();
    let mut detector = QuadDetector::new(QuadConfig::default()).unwrap();
    let mut checked = 0;
    for (i, l) in labels.iter().enumerate() {
        let (w, h, rgb) = format::load_rgb(&src.join(&l.file)).unwrap();
        let mut frame = Frame::new(w, h);
        frame.rgb = rgb.clone();
        // Does the robust detector find this bag within 0.5 px? Then it
        // must find every copy's labelled corners too.
        // (The robust detector is slow in debug builds: 3 sources suffice.)
        let found = if checked < 12 {
            detector.detect(&frame).unwrap()
        } else {
            None
        };
        let close = |a: &[[f64; 2]; 4], b: &[[f64; 2]; 4], tol: f64| {
            (0..4).all(|j| {
                ((a[j][0] - b[j][0]) * f64::from(w)).hypot((a[j][1] - b[j][1]) * f64::from(h)) < tol
            })
        };
        let rel = |d: &ibvsd::detect::Detection| {
            d.corners.map(|[u, v]| [u / f64::from(w), v / f64::from(h)])
        };
        let reliable = found.is_some_and(|d| close(&rel(&d), &l.corners, 0.5));
        for (k, t) in TRANSFORMS.iter().enumerate() {
            let al = &alabels[4 * i + k];
            let af = &aframes.rows[4 * i + k];
            assert_eq!(al.file, format::image_name(4 * i + k));
            assert_eq!(af.source, l.file);
            assert_eq!(af.trajectory, frames.rows[i].trajectory);
            assert_eq!(af.extra[aug], t.name());
            // Pixels: exactly the transformed source.
            let (aw, ah, argb) = format::load_rgb(&out.join(&al.file)).unwrap();
            assert_eq!((aw, ah), (w, h));
            assert!(argb == t.image(w, h, &rgb), "{} pixels", al.file);
            // Labels: the transformed truth, in the contract order.
            let moved = l.corners.map(|p| t.point(p));
            let px = |c: [[f64; 2]; 4]| c.map(|[x, y]| [x * f64::from(w), y * f64::from(h)]);
            let want = order_corners(px(moved));
            for j in 0..4 {
                for a in 0..2 {
                    assert!(
                        (px(al.corners)[j][a] - want[j][a]).abs() < 1e-9,
                        "{}: {:?} vs {want:?}",
                        al.file,
                        al.corners
                    );
                }
            }
            // Per-corner columns permuted with the corners.
            let (_, order) = t.corners(&l.corners, w, h);
            for (j, old) in order.iter().enumerate() {
                assert_eq!(af.extra[vis + j], frames.rows[i].extra[vis + old]);
            }
            if reliable {
                let mut f = Frame::new(w, h);
                f.rgb = argb;
                let d = detector.detect(&f).unwrap().expect("detected in the copy");
                assert!(
                    close(&rel(&d), &al.corners, 0.6),
                    "{}: labels do not follow the pixels",
                    al.file
                );
                checked += 1;
            }
        }
    }
    assert!(
        checked >= 8 && checked % 4 == 0,
        "too few reliably detected images ({checked}) to check labels"
    );
    // Splits: each source's 4 copies in its list.
    for name in ["train.txt", "test.txt", "fold1.txt", "fold2.txt"] {
        let a = format::read_list(&src.join("splits").join(name)).unwrap();
        let b = format::read_list(&out.join("splits").join(name)).unwrap();
        assert_eq!(b.len(), 4 * a.len(), "{name}");
        for (j, f) in a.iter().enumerate() {
            let i = labels.iter().position(|l| &l.file == f).unwrap();
            for k in 0..4 {
                assert_eq!(b[4 * j + k], format::image_name(4 * i + k));
            }
        }
    }
    // Re-splitting the augmented set keeps copies with their source.
    let s2 = split(
        &out,
        &SplitOptions {
            test: 0.25,
            folds: 2,
            seed: 3,
        },
    )
    .unwrap();
    for f in &s2.test {
        let src_file = &aframes.rows.iter().find(|r| &r.file == f).unwrap().source;
        for r in aframes.rows.iter().filter(|r| &r.source == src_file) {
            assert!(s2.test.contains(&r.file));
        }
    }
    // Wrong image size against meta.json: a clear error naming the file.
    let bad = tmp("aug-bad");
    std::fs::create_dir_all(&bad).unwrap();
    for f in ["labels.csv", "frames.csv", "meta.json"] {
        std::fs::copy(src.join(f), bad.join(f)).unwrap();
    }
    std::fs::create_dir_all(bad.join("images")).unwrap();
    for l in &labels {
        std::fs::copy(src.join(&l.file), bad.join(&l.file)).unwrap();
    }
    format::save_png(&bad.join(&labels[3].file), 64, 36, &vec![0u8; 64 * 36 * 3]).unwrap();
    let bad_out = tmp("aug-bad-out");
    let o = ibvsd(&[
        "dataset",
        "augment",
        bad.to_str().unwrap(),
        "--quiet",
        "--out",
        bad_out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("00003.png") && err.contains("64x36") && err.contains("320x180"),
        "{err}"
    );
    for d in [src, out, bad, bad_out] {
        let _ = std::fs::remove_dir_all(d);
    }
}
