//! JPEG-like compression artefacts: 8 × 8 block DCT quantisation of luma
//! (the standard JPEG luminance table scaled by quality) and 2 × 2 averaged
//! chroma. Real USB cameras (the ZED mini over UVC in MJPEG mode) deliver
//! such blocks and ringing; detectors trained without them overfit to
//! clean edges.

const QY: [f32; 64] = [
    16., 11., 10., 16., 24., 40., 51., 61., 12., 12., 14., 19., 26., 58., 60., 55., 14., 13., 16.,
    24., 40., 57., 69., 56., 14., 17., 22., 29., 51., 87., 80., 62., 18., 22., 37., 56., 68., 109.,
    103., 77., 24., 35., 55., 64., 81., 104., 113., 92., 49., 64., 78., 87., 103., 121., 120.,
    101., 72., 92., 95., 98., 112., 100., 103., 99.,
];

fn cos_table() -> [[f32; 8]; 8] {
    let mut c = [[0.0; 8]; 8];
    for (k, row) in c.iter_mut().enumerate() {
        let a = if k == 0 {
            (1.0f32 / 8.0).sqrt()
        } else {
            (2.0f32 / 8.0).sqrt()
        };
        for (n, v) in row.iter_mut().enumerate() {
            *v = a * ((2 * n + 1) as f32 * k as f32 * std::f32::consts::PI / 16.0).cos();
        }
    }
    c
}

/// Quantise `rgb` (W × H, RGB8) in place at JPEG `quality` (1–100).
pub(crate) fn quantise(rgb: &mut [u8], w: usize, h: usize, quality: u8) {
    let q = f32::from(quality.clamp(1, 100));
    let scale = if q < 50.0 {
        50.0 / q
    } else {
        (200.0 - 2.0 * q) / 100.0
    };
    let qt: [f32; 64] = QY.map(|v| (v * scale).max(1.0));
    let c = cos_table();
    let mut blk = [[0.0f32; 8]; 8];
    let mut tmp = [[0.0f32; 8]; 8];
    for by in (0..h).step_by(8) {
        for bx in (0..w).step_by(8) {
            // Luma of the block (edge blocks replicate the last pixel).
            for (y, row) in blk.iter_mut().enumerate() {
                for (x, v) in row.iter_mut().enumerate() {
                    let (px, py) = ((bx + x).min(w - 1), (by + y).min(h - 1));
                    let p = &rgb[3 * (py * w + px)..];
                    *v =
                        0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])
                            - 128.0;
                }
            }
            let orig = blk;
            // Forward DCT (rows then columns), quantise, inverse.
            for y in 0..8 {
                for k in 0..8 {
                    tmp[y][k] = (0..8).map(|n| c[k][n] * blk[y][n]).sum();
                }
            }
            for k in 0..8 {
                for x in 0..8 {
                    let v: f32 = (0..8).map(|n| c[k][n] * tmp[n][x]).sum();
                    let qv = qt[k * 8 + x];
                    blk[k][x] = (v / qv).round() * qv;
                }
            }
            for n in 0..8 {
                for x in 0..8 {
                    tmp[n][x] = (0..8).map(|k| c[k][n] * blk[k][x]).sum();
                }
            }
            for y in 0..8 {
                for n in 0..8 {
                    blk[y][n] = (0..8).map(|k| c[k][n] * tmp[y][k]).sum();
                }
            }
            for y in 0..8 {
                for x in 0..8 {
                    let (px, py) = (bx + x, by + y);
                    if px >= w || py >= h {
                        continue;
                    }
                    let d = blk[y][x] - orig[y][x];
                    let p = &mut rgb[3 * (py * w + px)..3 * (py * w + px) + 3];
                    for v in p.iter_mut() {
                        *v = (f32::from(*v) + d).round().clamp(0.0, 255.0) as u8;
                    }
                }
            }
        }
    }
    // Chroma at half resolution: average each 2 × 2 block's colour
    // difference from its luma.
    for y in (0..h.saturating_sub(1)).step_by(2) {
        for x in (0..w.saturating_sub(1)).step_by(2) {
            let idx =
                [(y, x), (y, x + 1), (y + 1, x), (y + 1, x + 1)].map(|(yy, xx)| 3 * (yy * w + xx));
            let luma = |rgb: &[u8], i: usize| {
                0.299 * f32::from(rgb[i])
                    + 0.587 * f32::from(rgb[i + 1])
                    + 0.114 * f32::from(rgb[i + 2])
            };
            let mut mean = [0.0f32; 3];
            for &i in &idx {
                let l = luma(rgb, i);
                for c in 0..3 {
                    mean[c] += (f32::from(rgb[i + c]) - l) * 0.25;
                }
            }
            for &i in &idx {
                let l = luma(rgb, i);
                for c in 0..3 {
                    rgb[i + c] = (l + mean[c]).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_image_survives_and_edges_ring() {
        let (w, h) = (16, 8);
        let mut img = vec![100u8; 3 * w * h];
        quantise(&mut img, w, h, 50);
        assert!(img.iter().all(|&v| (99..=101).contains(&v)));
        let mut edge: Vec<u8> = (0..w * h)
            .flat_map(|i| if i % w < 5 { [20; 3] } else { [220; 3] })
            .collect();
        let before = edge.clone();
        quantise(&mut edge, w, h, 30);
        assert_ne!(edge, before, "a sharp edge must pick up artefacts");
        let diff: i32 = edge
            .iter()
            .zip(&before)
            .map(|(a, b)| (*a as i32 - *b as i32).abs())
            .max()
            .unwrap();
        assert!(diff < 80, "artefacts stay bounded: {diff}");
    }
}
