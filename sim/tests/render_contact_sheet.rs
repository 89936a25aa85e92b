//! Generates docs/contact_sheet.png (run with `--ignored`): 16 frames of the
//! frozen test set, 4 × 4, 320 × 180 each, for judging realism by eye.

use ibvs_sim::render::testset;

#[test]
#[ignore = "tool: writes docs/contact_sheet.png"]
fn contact_sheet() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let images = testset::load(&root.join("testsets/v1.json")).expect("load spec");
    let subsets = testset::SUBSETS;
    // Pick 16 frames spread over the subsets (2–3 each).
    let mut picks = Vec::new();
    for k in 0..16 {
        let name = subsets[k % subsets.len()];
        let nth = k / subsets.len();
        let img = images
            .iter()
            .filter(|t| t.subset == name)
            .nth(nth * 7 + 3)
            .expect("subset has images");
        picks.push(img.clone());
    }
    let (w, h) = (320usize, 180usize);
    let mut sheet = image::RgbImage::new(4 * w as u32, 4 * h as u32);
    let mut buf = vec![0u8; 3 * w * h];
    for (k, t) in picks.iter().enumerate() {
        testset::render_test_image(t, &mut buf).expect("render");
        let (ox, oy) = ((k % 4) * w, (k / 4) * h);
        for y in 0..h {
            for x in 0..w {
                let p = &buf[3 * (y * w + x)..3 * (y * w + x) + 3];
                sheet.put_pixel(
                    (ox + x) as u32,
                    (oy + y) as u32,
                    image::Rgb([p[0], p[1], p[2]]),
                );
            }
        }
    }
    let out = root.join("../docs/contact_sheet.png");
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    sheet.save(&out).expect("write png");
    eprintln!("wrote {}", out.display());
}
