//! The frozen test set renders, and every ground-truth corner is in view.

use ibvs_sim::render::testset::{self, SUBSETS, V2_SUBSETS};

use super::frames;

fn spec_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("testsets/v1.json")
}

fn v2_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("testsets/v2.json")
}

#[test]
#[ignore = "tool: (re)writes sim/testsets/v2.json; the committed file is frozen"]
fn write_testset_v2() {
    let spec = testset::generate_v2();
    let json = serde_json::to_string_pretty(&spec).unwrap();
    std::fs::write(v2_path(), json + "\n").unwrap();
}

/// FNV-1a of the first image of each v2 subset, as frozen.
const V2_FIRST: [(&str, u64); 5] = [
    ("kraft_paper-000", 0x9e47_cca6_4648_6f7c),
    ("check_table-000", 0xff07_1a4a_826b_98d7),
    ("serif_font-000", 0xe8a9_5638_2cc9_e5c5),
    ("all_held_out-000", 0x52c0_7a3a_d347_5b7b),
    ("empty-000", 0xfb32_bd5a_686c_5a4d),
];

/// CI's only check of v2 (its accuracy is measured once, by hand, at the
/// end of a model's training): it loads, has its subsets' sizes, the frames
/// without a tea bag see none of it, and the first image of each subset
/// renders to its frozen bytes.
#[test]
fn v2_loads_and_its_first_images_render_as_frozen() {
    let images = testset::load(&v2_path()).expect("load v2");
    let bag = images.iter().filter(|t| !t.is_empty()).count();
    let empty = images.iter().filter(|t| t.is_empty()).count();
    assert!(
        bag >= 600 && empty >= 200,
        "{bag} with a tea bag, {empty} without"
    );
    for s in V2_SUBSETS {
        assert!(images.iter().any(|t| t.subset == s), "subset {s}");
    }
    assert!(
        images
            .iter()
            .all(|t| t.look.is_some() && t.renderer_version == 4)
    );
    let k = images[0].intrinsics.unwrap();
    let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
    let mut got = Vec::new();
    for (id, _) in V2_FIRST {
        let t = images.iter().find(|t| t.id == id).expect(id);
        let gt = testset::render_test_image(t, &mut buf).unwrap_or_else(|e| panic!("{id}: {e}"));
        assert_eq!(
            gt.all_in_image(),
            !t.is_empty(),
            "{id}: corners {:?}",
            gt.corners
        );
        got.push((id, frames::fnv(&buf)));
    }
    assert_eq!(got, V2_FIRST, "re-record only with a new test set");
    for t in images.iter().filter(|t| t.is_empty()).take(40) {
        let gt = testset::ground_truth(t);
        assert!(
            gt.corners
                .iter()
                .all(|c| !(0.0..320.0).contains(&c[0]) || !(0.0..180.0).contains(&c[1])),
            "{}: {:?}",
            t.id,
            gt.corners
        );
    }
}

#[test]
#[ignore = "tool: (re)writes sim/testsets/v1.json; the committed file is frozen"]
fn write_testset_v1() {
    let spec = testset::generate_v1();
    let json = serde_json::to_string_pretty(&spec).unwrap();
    std::fs::write(spec_path(), json + "\n").unwrap();
}

#[test]
fn v1_renders_with_every_corner_in_view() {
    let images = testset::load(&spec_path()).expect("load v1");
    assert!(images.len() >= 400, "{} images", images.len());
    for s in SUBSETS {
        let n = images.iter().filter(|t| t.subset == s).count();
        assert!(n >= 60, "subset {s} has {n} images");
    }
    let mut ids: Vec<_> = images.iter().map(|t| t.id.as_str()).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), images.len(), "ids are unique");
    let k = images[0].intrinsics.unwrap();
    let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
    // Ground truth of every image; pixels of every third (all subsets are
    // interleaved by index) to keep the suite fast on two shared cores.
    for (n, t) in images.iter().enumerate() {
        let gt = if n % 3 == 0 {
            testset::render_test_image(t, &mut buf).unwrap_or_else(|e| panic!("{}: {e}", t.id))
        } else {
            testset::ground_truth(t)
        };
        assert!(gt.all_in_image(), "{}: corners {:?}", t.id, gt.corners);
        for d in gt.depth {
            assert!((0.05..0.5).contains(&d), "{}: depth {d}", t.id);
        }
        if n % 3 != 0 {
            continue;
        }
        // Not a blank frame: the image has contrast.
        let (lo, hi) = buf
            .iter()
            .fold((255u8, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        assert!(hi - lo > 40, "{}: flat image {lo}..{hi}", t.id);
    }
}

#[test]
fn load_names_the_file_on_errors() {
    let dir = std::env::temp_dir().join(format!("ibvs-testset-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"name\": 3}").unwrap();
    let e = testset::load(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.json"), "{e}");
    let missing = dir.join("missing.json");
    let e = testset::load(&missing).unwrap_err().to_string();
    assert!(e.contains("missing.json"), "{e}");
}
