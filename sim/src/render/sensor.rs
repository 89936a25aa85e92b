//! The sensor stage: vignetting, noise and the sRGB response.

use super::texture::hash64;
use super::view::Finish;

impl Finish<'_> {
    /// One pixel: `idx` is its index in the image (seeds its noise).
    #[inline(always)]
    pub(super) fn pixel(&self, idx: usize, rgb: [f32; 3], r2: f32, px: &mut [u8]) {
        let v = (1.0 - self.vig * r2).max(0.0);
        let h1 = hash64(self.noise_seed ^ idx as u64);
        let u = |h: u64, s: u32| ((h >> s) & 0xFFFF) as f32 * (1.0 / 65536.0);
        // Mostly luma noise (triangular) with a smaller chroma part, as
        // a camera's ISP leaves it after demosaicing and chroma
        // denoising; one hash per pixel.
        let common = 0.85 * (u(h1, 0) + u(h1, 16) - 1.0);
        let (cr, cb) = (u(h1, 32) - 0.5, u(h1, 48) - 0.5);
        let tri = [
            common + 0.5 * cr,
            common - 0.25 * (cr + cb),
            common + 0.5 * cb,
        ];
        // Shot noise from the pixel's luminance: one square root, not three.
        let lum = (0.3 * rgb[0] + 0.59 * rgb[1] + 0.11 * rgb[2]) * v;
        let sigma = (self.read_noise + self.shot_noise * lum.max(0.0).sqrt()) * 2.449;
        for c in 0..3 {
            let s = (rgb[c] * v).max(0.0);
            let val = s + sigma * tri[c];
            px[c] = self.lut[((val.clamp(0.0, 1.0)) * (LUT_N - 1) as f32) as usize];
        }
    }

    /// A row of pixels starting at image index `base`; `rgb` holds the
    /// row's R values, then its G, then its B (planar, see [`put`]).
    pub(super) fn row(&self, base: usize, rgb: &[f32], r2: &[f32], out: &mut [u8]) {
        let n = r2.len();
        assert!(rgb.len() == 3 * n && out.len() == 3 * n);
        let mut i0 = 0;
        #[cfg(target_arch = "x86_64")]
        if self.simd && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 detected just above; `rgb` and `out` match `r2`.
            i0 = unsafe { super::simd::finish_row(self, base, rgb, r2, out) };
        }
        for i in i0..n {
            let c = [rgb[i], rgb[n + i], rgb[2 * n + i]];
            self.pixel(base + i, c, r2[i], &mut out[3 * i..3 * i + 3]);
        }
    }
}

pub(super) const LUT_N: usize = 4096;

pub(super) fn srgb_lut() -> Vec<u8> {
    (0..LUT_N)
        .map(|i| {
            let l = i as f64 / (LUT_N - 1) as f64;
            let s = if l <= 0.003_130_8 {
                12.92 * l
            } else {
                1.055 * l.powf(1.0 / 2.4) - 0.055
            };
            (s * 255.0).round().clamp(0.0, 255.0) as u8
        })
        .collect()
}
