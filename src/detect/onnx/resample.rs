//! Resize an RGB frame to the model's input size and normalise it straight
//! into the input tensor, without allocating per frame.
//!
//! Resampling is separable: each axis has a table of (source index, weight)
//! taps. An axis that shrinks uses area (box) weights — every source pixel
//! contributes by how much of it the output pixel covers, which is what
//! keeps thin target edges from aliasing at 1280→320 — and an axis that
//! grows uses bilinear weights between pixel centres. Tables depend only on
//! the frame size, so they (and the one-row scratch buffer) are rebuilt, and
//! may allocate, only when the camera's resolution changes.

use super::contract::{Layout, Preprocess};

/// Taps for one axis: output `i` uses `taps[start[i]..start[i + 1]]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AxisTaps {
    src_len: usize,
    dst_len: usize,
    start: Vec<u32>,
    taps: Vec<(u32, f32)>,
}

impl AxisTaps {
    /// Weights mapping `src_len` pixels onto `dst_len` (both > 0).
    pub fn new(src_len: usize, dst_len: usize) -> Self {
        let mut t = AxisTaps::default();
        t.rebuild(src_len, dst_len);
        t
    }

    /// Recomputes the table in place (reusing its memory).
    pub fn rebuild(&mut self, src_len: usize, dst_len: usize) {
        self.src_len = src_len;
        self.dst_len = dst_len;
        self.start.clear();
        self.taps.clear();
        let ratio = src_len as f64 / dst_len as f64;
        for i in 0..dst_len {
            self.start.push(self.taps.len() as u32);
            if src_len == dst_len {
                self.taps.push((i as u32, 1.0));
            } else if src_len > dst_len {
                // Area: output i covers source [i·r, (i+1)·r).
                let (lo, hi) = (i as f64 * ratio, (i + 1) as f64 * ratio);
                let mut j = lo.floor() as usize;
                while (j as f64) < hi && j < src_len {
                    let overlap = (hi.min(j as f64 + 1.0) - lo.max(j as f64)).max(0.0);
                    if overlap > 0.0 {
                        self.taps.push((j as u32, (overlap / ratio) as f32));
                    }
                    j += 1;
                }
            } else {
                // Bilinear between centres, clamped at the borders.
                let x = ((i as f64 + 0.5) * ratio - 0.5).clamp(0.0, (src_len - 1) as f64);
                let j0 = x.floor() as usize;
                let j1 = (j0 + 1).min(src_len - 1);
                let f = x - j0 as f64;
                self.taps.push((j0 as u32, (1.0 - f) as f32));
                if j1 != j0 && f > 0.0 {
                    self.taps.push((j1 as u32, f as f32));
                }
            }
        }
        self.start.push(self.taps.len() as u32);
    }

    /// Whether the table maps `src_len` → `dst_len`.
    pub fn fits(&self, src_len: usize, dst_len: usize) -> bool {
        self.src_len == src_len && self.dst_len == dst_len && !self.start.is_empty()
    }

    /// The taps of output pixel `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[(u32, f32)] {
        &self.taps[self.start[i] as usize..self.start[i + 1] as usize]
    }
}

/// Resizes and normalises frames into a model input buffer.
#[derive(Debug, Clone)]
pub struct Resampler {
    width: usize,
    height: usize,
    layout: Layout,
    gain: [f32; 3],
    offset: [f32; 3],
    xs: AxisTaps,
    ys: AxisTaps,
    /// One vertically filtered source row (3 · source width values).
    row: Vec<f32>,
}

impl Resampler {
    /// For a model input of `width` × `height` in `layout`.
    pub fn new(width: usize, height: usize, layout: Layout, pre: &Preprocess) -> Self {
        let (gain, offset) = pre.affine();
        Resampler {
            width,
            height,
            layout,
            gain,
            offset,
            xs: AxisTaps::default(),
            ys: AxisTaps::default(),
            row: Vec::new(),
        }
    }

    /// Number of f32 values the output buffer holds (3·H·W).
    pub fn len(&self) -> usize {
        3 * self.width * self.height
    }

    /// Always false (a model input has at least one pixel).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Writes the normalised, resized frame into `out` (`len()` values).
    /// `rgb` is tightly packed, `3 · src_w · src_h` bytes; the caller checks
    /// the sizes.
    pub fn run(&mut self, rgb: &[u8], src_w: usize, src_h: usize, out: &mut [f32]) {
        debug_assert_eq!(rgb.len(), 3 * src_w * src_h);
        debug_assert_eq!(out.len(), self.len());
        if !self.xs.fits(src_w, self.width) {
            self.xs.rebuild(src_w, self.width);
        }
        if !self.ys.fits(src_h, self.height) {
            self.ys.rebuild(src_h, self.height);
        }
        // Two passes: first the vertical taps into one f32 row of source
        // width (contiguous, so it vectorises), then the horizontal taps of
        // that row, with the normalisation, into the tensor.
        let stride = 3 * src_w;
        if self.row.len() != stride {
            self.row.resize(stride, 0.0);
        }
        let plane = self.width * self.height;
        for y in 0..self.height {
            self.row.fill(0.0);
            for &(sy, wy) in self.ys.of(y) {
                let src = &rgb[sy as usize * stride..(sy as usize + 1) * stride];
                for (acc, &p) in self.row.iter_mut().zip(src) {
                    *acc += wy * f32::from(p);
                }
            }
            for x in 0..self.width {
                let mut acc = [0.0f32; 3];
                for &(sx, wx) in self.xs.of(x) {
                    let p = &self.row[3 * sx as usize..3 * sx as usize + 3];
                    acc[0] += wx * p[0];
                    acc[1] += wx * p[1];
                    acc[2] += wx * p[2];
                }
                let pix = y * self.width + x;
                for c in 0..3 {
                    let v = acc[c] * self.gain[c] + self.offset[c];
                    match self.layout {
                        Layout::Nchw => out[c * plane + pix] = v,
                        Layout::Nhwc => out[3 * pix + c] = v,
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sums_to_one(t: &AxisTaps, n: usize) {
        for i in 0..n {
            let s: f32 = t.of(i).iter().map(|x| x.1).sum();
            assert!((s - 1.0).abs() < 1e-5, "output {i}: weights sum to {s}");
        }
    }

    #[test]
    fn weights_sum_to_one() {
        for (s, d) in [
            (1280, 320),
            (640, 320),
            (333, 320),
            (320, 320),
            (160, 320),
            (100, 7),
            (7, 100),
        ] {
            sums_to_one(&AxisTaps::new(s, d), d);
        }
    }

    #[test]
    fn integer_downscale_is_a_box_mean() {
        let t = AxisTaps::new(8, 2);
        assert_eq!(t.of(1), &[(4, 0.25), (5, 0.25), (6, 0.25), (7, 0.25)]);
    }

    #[test]
    fn fractional_area_weights_overlap() {
        // 3 → 2: output 0 covers [0, 1.5): all of pixel 0, half of pixel 1.
        let t = AxisTaps::new(3, 2);
        let w: Vec<_> = t.of(0).to_vec();
        assert_eq!(w.len(), 2);
        assert!((w[0].1 - 2.0 / 3.0).abs() < 1e-6 && (w[1].1 - 1.0 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn constant_frame_stays_constant_and_layouts_differ() {
        let pre = Preprocess {
            scale: 1.0 / 255.0,
            mean: [0.1, 0.2, 0.3],
            std: [0.5, 0.5, 0.5],
        };
        for (sw, sh) in [(320, 180), (1280, 720), (100, 60)] {
            let mut rgb = vec![0u8; 3 * sw * sh];
            for px in rgb.chunks_mut(3) {
                px.copy_from_slice(&[255, 128, 0]);
            }
            for layout in [Layout::Nchw, Layout::Nhwc] {
                let mut r = Resampler::new(32, 18, layout, &pre);
                let mut out = vec![0.0; r.len()];
                r.run(&rgb, sw, sh, &mut out);
                let want = [
                    (1.0 - 0.1) / 0.5,
                    (128.0 / 255.0 - 0.2) / 0.5,
                    (0.0 - 0.3) / 0.5,
                ];
                for (i, v) in out.iter().enumerate() {
                    let c = match layout {
                        Layout::Nchw => i / (32 * 18),
                        Layout::Nhwc => i % 3,
                    };
                    assert!(
                        (v - want[c]).abs() < 1e-4,
                        "{layout:?} {sw}x{sh} [{i}] = {v}"
                    );
                }
            }
        }
    }

    #[test]
    fn downscale_keeps_left_right() {
        // Left half red, right half blue at 64x8 → 4x2: left outputs red.
        let (sw, sh) = (64, 8);
        let mut rgb = vec![0u8; 3 * sw * sh];
        for y in 0..sh {
            for x in 0..sw {
                let i = 3 * (y * sw + x);
                if x < sw / 2 {
                    rgb[i] = 255
                } else {
                    rgb[i + 2] = 255
                }
            }
        }
        let mut r = Resampler::new(4, 2, Layout::Nhwc, &Preprocess::default());
        let mut out = vec![0.0; r.len()];
        r.run(&rgb, sw, sh, &mut out);
        assert_eq!(&out[0..3], &[1.0, 0.0, 0.0]);
        assert_eq!(&out[9..12], &[0.0, 0.0, 1.0]);
    }
}
