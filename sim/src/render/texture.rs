//! Procedural noise and precomputed textures.
//!
//! Textures are generated once per scene (tens of milliseconds) so that the
//! per-pixel work during rendering is one bilinear lookup, not a noise sum.

/// SplitMix64: a fast, well-mixed 64-bit hash used for lattice noise and
/// per-pixel sensor noise.
#[inline(always)]
pub(crate) fn hash64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// floor() without the libm call (baseline x86-64 has no SSE4.1 round).
#[inline(always)]
pub(crate) fn ffloor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x { t - 1.0 } else { t }
}

#[inline(always)]
fn lattice(ix: i32, iy: i32, seed: u32) -> f32 {
    // A cheap 32-bit integer hash (lowbias32); plenty for texture noise.
    let mut h =
        (ix as u32).wrapping_mul(0x8DA6_B343) ^ (iy as u32).wrapping_mul(0xD816_3841) ^ seed;
    h ^= h >> 16;
    h = h.wrapping_mul(0x7FEB_352D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846C_A68B);
    h ^= h >> 16;
    (h >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Value noise in [0, 1) with smooth interpolation, unit lattice spacing.
#[inline]
pub(crate) fn value_noise(x: f32, y: f32, seed: u64) -> f32 {
    let seed = (seed ^ (seed >> 32)) as u32;
    let (fx, fy) = (ffloor(x), ffloor(y));
    let (ix, iy) = (fx as i32, fy as i32);
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let a = lattice(ix, iy, seed);
    let b = lattice(ix + 1, iy, seed);
    let c = lattice(ix, iy + 1, seed);
    let d = lattice(ix + 1, iy + 1, seed);
    let top = a + (b - a) * tx;
    let bot = c + (d - c) * tx;
    top + (bot - top) * ty
}

/// Value noise whose lattice repeats every `px` × `py` cells, so a texture
/// built from it tiles without a seam.
pub(crate) fn value_noise_p(x: f32, y: f32, seed: u64, px: i32, py: i32) -> f32 {
    let seed = (seed ^ (seed >> 32)) as u32;
    let (fx, fy) = (ffloor(x), ffloor(y));
    let (ix, iy) = (fx as i32, fy as i32);
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let (x0, x1) = (ix.rem_euclid(px), (ix + 1).rem_euclid(px));
    let (y0, y1) = (iy.rem_euclid(py), (iy + 1).rem_euclid(py));
    let a = lattice(x0, y0, seed);
    let b = lattice(x1, y0, seed);
    let c = lattice(x0, y1, seed);
    let d = lattice(x1, y1, seed);
    let top = a + (b - a) * tx;
    let bot = c + (d - c) * tx;
    top + (bot - top) * ty
}

/// Periodic fractal noise over the unit tile: `fx` × `fy` cells in the
/// first octave (doubling per octave), normalised to about [0, 1].
pub(crate) fn fbm_p(x: f32, y: f32, fx: i32, fy: i32, octaves: u32, seed: u64) -> f32 {
    let (mut sum, mut amp, mut norm) = (0.0, 1.0, 0.0);
    let (mut px, mut py) = (fx.max(1), fy.max(1));
    for o in 0..octaves {
        sum += amp
            * value_noise_p(
                x * px as f32,
                y * py as f32,
                seed.wrapping_add(o as u64 * 7919),
                px,
                py,
            );
        norm += amp;
        amp *= 0.5;
        px *= 2;
        py *= 2;
    }
    sum / norm
}

/// Fractal sum of `octaves` value-noise layers, normalised to about [0, 1].
pub(crate) fn fbm(x: f32, y: f32, octaves: u32, seed: u64) -> f32 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amp * value_noise(x * f, y * f, seed.wrapping_add(o as u64 * 7919));
        norm += amp;
        amp *= 0.5;
        f *= 2.03;
    }
    sum / norm
}

/// A texture of four channels in [0, 1] (linear RGB plus a per-texel
/// parameter, e.g. paper transmission), stored as 8-bit square roots: 4
/// bytes a texel keeps the table texture in cache, and the square-root
/// code keeps dark tones free of banding.
#[derive(Debug, Clone)]
pub(crate) struct Texture {
    pub w: usize,
    pub h: usize,
    pub data: Vec<[u8; 4]>,
}

#[inline(always)]
fn encode(v: f32) -> u8 {
    (v.clamp(0.0, 1.0).sqrt() * 255.0 + 0.5) as u8
}

impl Texture {
    /// Fill a `w`×`h` texture from `f(tx, ty)` with texel centres at +0.5.
    /// Texels are stored in 4 × 4 blocks (one 64-byte cache line each), so
    /// a bilinear footprint usually touches one line whatever the view
    /// direction; `w` and `h` are rounded up to multiples of 4.
    ///
    /// Always inlined: each caller's closure then runs in its own loop
    /// with the caller's constants (out of line, `Scene::new` took 14 %
    /// more instructions).
    #[inline(always)]
    pub fn generate(w: usize, h: usize, mut f: impl FnMut(f32, f32) -> [f32; 4]) -> Self {
        let (w, h) = (w.div_ceil(4) * 4, h.div_ceil(4) * 4);
        let mut t = Self {
            w,
            h,
            data: vec![[0; 4]; w * h],
        };
        for ty in 0..h {
            for tx in 0..w {
                let i = t.index(tx, ty);
                t.data[i] = f(tx as f32 + 0.5, ty as f32 + 0.5).map(encode);
            }
        }
        t
    }

    #[inline(always)]
    fn index(&self, x: usize, y: usize) -> usize {
        (((y >> 2) * (self.w >> 2) + (x >> 2)) << 4) | ((y & 3) << 2) | (x & 3)
    }

    /// Raw texel (decoded).
    pub fn texel(&self, x: usize, y: usize) -> [f32; 4] {
        self.data[self.index(x, y)].map(|v| {
            let f = f32::from(v) / 255.0;
            f * f
        })
    }

    /// The next mip level: half the size, 2 × 2 box average in linear values.
    pub fn half(&self) -> Self {
        let src = self;
        Self::generate(self.w / 2, self.h / 2, |x, y| {
            let (x, y) = ((x - 0.5) as usize * 2, (y - 0.5) as usize * 2);
            let mut o = [0.0; 4];
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let t = src.texel((x + dx).min(src.w - 1), (y + dy).min(src.h - 1));
                for k in 0..4 {
                    o[k] += t[k] * 0.25;
                }
            }
            o
        })
    }

    /// Bilinear lookup at texel coordinates (centres at +0.5), wrapping;
    /// the texture's sides must be powers of two.
    #[inline]
    #[cfg(test)]
    pub fn sample_wrap(&self, x: f32, y: f32) -> [f32; 4] {
        self.sample_wrap_n::<4>(x, y)
    }

    /// The first `N` channels of [`Texture::sample_wrap`] (same values,
    /// less work: the table needs three, the grain texture one).
    #[inline(always)]
    pub fn sample_wrap_n<const N: usize>(&self, x: f32, y: f32) -> [f32; N] {
        let (x, y) = (x - 0.5, y - 0.5);
        let (fx, fy) = (ffloor(x), ffloor(y));
        let (tx, ty) = (x - fx, y - fy);
        let (mw, mh) = (self.w - 1, self.h - 1);
        let x0 = (fx as i32 as usize) & mw;
        let y0 = (fy as i32 as usize) & mh;
        let x1 = (x0 + 1) & mw;
        let y1 = (y0 + 1) & mh;
        self.blend_n::<N>(x0, y0, x1, y1, tx, ty)
    }

    #[inline(always)]
    fn blend_n<const N: usize>(
        &self,
        x0: usize,
        y0: usize,
        x1: usize,
        y1: usize,
        tx: f32,
        ty: f32,
    ) -> [f32; N] {
        // The block index separates into a column part and a row part, so
        // the four texels cost two of each instead of four full indices.
        let col = |x: usize| ((x >> 2) << 4) | (x & 3);
        let row = |y: usize| (((y >> 2) * (self.w >> 2)) << 4) | ((y & 3) << 2);
        let (c0, c1, r0, r1) = (col(x0), col(x1), row(y0), row(y1));
        let a = self.data[r0 + c0];
        let b = self.data[r0 + c1];
        let c = self.data[r1 + c0];
        let d = self.data[r1 + c1];
        let (wa, wb, wc, wd) = (
            (1.0 - tx) * (1.0 - ty),
            tx * (1.0 - ty),
            (1.0 - tx) * ty,
            tx * ty,
        );
        const S: f32 = 1.0 / 255.0;
        std::array::from_fn(|k| {
            let v = (f32::from(a[k]) * wa
                + f32::from(b[k]) * wb
                + f32::from(c[k]) * wc
                + f32::from(d[k]) * wd)
                * S;
            v * v
        })
    }

    /// Bilinear lookup at texel coordinates (centres at +0.5), clamped.
    #[inline(always)]
    pub fn sample_clamp(&self, x: f32, y: f32) -> [f32; 4] {
        let xm = (self.w - 1) as f32;
        let ym = (self.h - 1) as f32;
        let x = (x - 0.5).clamp(0.0, xm);
        let y = (y - 0.5).clamp(0.0, ym);
        let (fx, fy) = (ffloor(x), ffloor(y));
        let (x0, y0) = (fx as usize, fy as usize);
        let x1 = (x0 + 1).min(self.w - 1);
        let y1 = (y0 + 1).min(self.h - 1);
        self.blend_n::<4>(x0, y0, x1, y1, x - fx, y - fy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_deterministic() {
        for i in 0..1000 {
            let (x, y) = (i as f32 * 0.37, i as f32 * 0.11 - 20.0);
            let n = fbm(x, y, 4, 9);
            assert!((0.0..=1.0).contains(&n), "{n}");
            assert_eq!(n, fbm(x, y, 4, 9));
        }
        assert_ne!(value_noise(0.5, 0.5, 1), value_noise(0.5, 0.5, 2));
    }

    #[test]
    fn bilinear_wraps_and_clamps() {
        // Texel centres at 0.5 and 1.5 hold 0.25 and 1.0 (stored as sqrt).
        let t = Texture::generate(2, 1, |x, _| [(x / 1.5).min(1.0).powi(2), 0.0, 0.0, 0.0]);
        let t = Texture {
            w: 2,
            h: 1,
            data: vec![t.data[0], t.data[1]],
        };
        let mid = ((85.0f32 + 255.0) / 2.0 / 255.0).powi(2);
        assert!((t.sample_wrap(1.0, 0.5)[0] - mid).abs() < 1e-3);
        assert!(
            (t.sample_wrap(2.0, 0.5)[0] - mid).abs() < 1e-3,
            "wraps between last and first"
        );
        assert!((t.sample_clamp(5.0, 0.5)[0] - 1.0).abs() < 1e-6);
        assert_eq!(ffloor(-0.5), -1.0);
        assert_eq!(ffloor(2.0), 2.0);
        assert_eq!(ffloor(2.7), 2.0);
    }
}
