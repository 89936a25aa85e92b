//! Time per 320×180 frame of the classical detectors (criterion reports the
//! median): both quad methods and the AprilTag detector.
//!
//! Run: `cargo bench --bench detect`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ibvsd::camera::Frame;
use ibvsd::detect::KeypointDetector;
use ibvsd::detect::apriltag::{AprilTagConfig, AprilTagDetector};
use ibvsd::detect::quad::{QuadConfig, QuadDetector, QuadMethod};

/// A light, slightly rotated quadrilateral on a darker textured table,
/// 4×4 supersampled (the detector sees a realistic anti-aliased edge).
fn frame() -> Frame {
    let q = [[101.3, 52.7], [221.6, 57.2], [214.1, 131.4], [96.8, 126.9]];
    let (w, h) = (320u32, 180u32);
    let mut f = Frame::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let mut n = 0;
            for s in 0..16 {
                let px = f64::from(x) + (f64::from(s % 4) + 0.5) / 4.0;
                let py = f64::from(y) + (f64::from(s / 4) + 0.5) / 4.0;
                let inside = (0..4).all(|i| {
                    let (a, b) = (q[i], q[(i + 1) % 4]);
                    (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]) >= 0.0
                });
                n += u32::from(inside);
            }
            let texture = ((x * 7 + y * 13) % 11) as f64;
            let g = 80.0 + texture + (200.0 - 80.0) * f64::from(n) / 16.0;
            let i = 3 * (y * w + x) as usize;
            f.rgb[i..i + 3].copy_from_slice(&[g as u8, g as u8, (g * 0.9) as u8]);
        }
    }
    f
}

fn bench(c: &mut Criterion) {
    let f = frame();
    for m in [QuadMethod::ExtremeLines, QuadMethod::Robust] {
        let mut det = QuadDetector::new(QuadConfig::with_method(m)).unwrap();
        assert!(
            det.detect(&f).unwrap().is_some(),
            "{m:?} finds the bench quad"
        );
        c.bench_function(&format!("{}_320x180", det.name()), |b| {
            b.iter(|| black_box(det.detect(black_box(&f)).unwrap()))
        });
    }
    let mut tags = AprilTagDetector::new(AprilTagConfig::default()).unwrap();
    c.bench_function("apriltag_320x180_no_tags", |b| {
        b.iter(|| black_box(tags.detect(black_box(&f)).unwrap()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
