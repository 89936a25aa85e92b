//! The frozen test set renders, and every ground-truth corner is in view.

use ibvs_sim::render::testset::{self, SUBSETS};

fn spec_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("testsets/v1.json")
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
