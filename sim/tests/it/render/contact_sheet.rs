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
    // Sensor noise compresses poorly: to keep the committed PNG under 1 MB
    // the sheet (only the sheet) is stored at 5 bits per channel, which the
    // noise hides; best compression does the rest.
    for v in sheet.iter_mut() {
        *v = (*v & 0xF8) | 0x04;
    }
    let file = std::fs::File::create(&out).expect("create png");
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::Adaptive,
    );
    image::ImageEncoder::write_image(
        enc,
        sheet.as_raw(),
        sheet.width(),
        sheet.height(),
        image::ExtendedColorType::Rgb8,
    )
    .expect("write png");
    eprintln!("wrote {}", out.display());
}

/// A 640 × 360 close-up of the default scene written to the temp dir, for
/// looking at the paper, seal and tea at higher resolution.
#[test]
#[ignore = "tool: writes a close-up PNG to the temp dir"]
fn closeup() {
    use ibvs_sim::render::*;
    let k = Intrinsics::zed_mini_720p().scaled(0.5);
    let mut p = SceneParams::random(12, &Ranges::default());
    p.bag_mut().unwrap().center = [0.27, 0.0];
    let (buf, _) =
        render_once(&p, k, &look_at_pose([0.27, 0.0, 0.0], 0.13, 0.3, 3.0, 0.2)).unwrap();
    let img = image::RgbImage::from_raw(k.width, k.height, buf).unwrap();
    let out = std::env::temp_dir().join("ibvs_closeup.png");
    img.save(&out).unwrap();
    eprintln!("wrote {}", out.display());
}
