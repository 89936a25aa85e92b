//! AVX2 version of the table-only pixel path, eight pixels at a time.
//!
//! Four in five pixels of a typical frame see only the table (no shape
//! nearby), and there the scene is the table texture times the lighting.
//! This kernel evaluates exactly the operations of the scalar
//! `Scene::sample_table` — same IEEE operations in the same order, no fused
//! multiply-adds — so its pixels are bit-identical to the scalar path (a
//! unit test checks that). Groups that the kernel does not cover (mixed mip
//! levels in one group, coordinates beyond `i32` texel range) are
//! reported back and rendered by the scalar code.
//!
//! `table`: the table-only kernels and the ray hits; `bag`: the tea bag's
//! interior and outline; `finish`: the sensor stage. This module holds the
//! lane helpers they share.

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;

mod bag;
mod finish;
mod table;

pub(crate) use bag::bag8;
pub(crate) use finish::finish_row;
pub(crate) use table::{HitPose, hit8, table_run, table8};

/// Eight lanes of a precomputed splat (a load the compiler can fold into
/// the instruction that uses it).
#[inline]
#[target_feature(enable = "avx2")]
fn ld(a: &[f32; 8]) -> __m256 {
    // SAFETY: `a` holds eight floats.
    unsafe { _mm256_loadu_ps(a.as_ptr()) }
}

/// [`ld`] for integer lanes.
#[inline]
#[target_feature(enable = "avx2")]
fn ldi(a: &[i32; 8]) -> __m256i {
    // SAFETY: `a` holds eight i32.
    unsafe { _mm256_loadu_si256(a.as_ptr() as *const __m256i) }
}

/// `ffloor` of texel coordinates (x − 0.5) as floats and integer texel
/// indices; coordinates must be within ±2²⁴ (checked by the caller).
#[inline]
#[target_feature(enable = "avx2")]
fn floor_frac(x: __m256) -> (__m256i, __m256) {
    // Same as texture::ffloor: truncate, then step down where that rounded up.
    let xi = _mm256_cvttps_epi32(x);
    let t = _mm256_cvtepi32_ps(xi);
    let up = _mm256_cmp_ps(t, x, _CMP_GT_OQ);
    let f = _mm256_sub_ps(t, _mm256_and_ps(up, _mm256_set1_ps(1.0)));
    (_mm256_cvttps_epi32(f), _mm256_sub_ps(x, f))
}

/// Bilinear lookup of the first `N` channels, like `Texture::sample_wrap_n`,
/// reading texels from `base` with gather scale `SCALE`: 4 for a texture's
/// own 4-byte texels, 1 for a copy of its first channel as bytes (same
/// layout; N = 1 only). `m`: the texture's width − 1, height − 1 and
/// width / 4, splatted (`tex_masks`).
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn sample_wrap_from<const N: usize, const SCALE: i32>(
    m: &[[i32; 8]; 3],
    base: *const i32,
    x: __m256,
    y: __m256,
) -> [__m256; N] {
    unsafe {
        let half = _mm256_set1_ps(0.5);
        let (ix, tx) = floor_frac(_mm256_sub_ps(x, half));
        let (iy, ty) = floor_frac(_mm256_sub_ps(y, half));
        let mw = ldi(&m[0]);
        let mh = ldi(&m[1]);
        let one_i = _mm256_set1_epi32(1);
        let x0 = _mm256_and_si256(ix, mw);
        let y0 = _mm256_and_si256(iy, mh);
        let x1 = _mm256_and_si256(_mm256_add_epi32(x0, one_i), mw);
        let y1 = _mm256_and_si256(_mm256_add_epi32(y0, one_i), mh);
        gather_blend::<N, SCALE>(ldi(&m[2]), base, x0, y0, x1, y1, tx, ty)
    }
}

/// Gather the four texels around each lane and blend their first `N`
/// channels, as `Texture::blend_n`; `bw`: the texture's width / 4 in
/// every lane.
#[inline]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn gather_blend<const N: usize, const SCALE: i32>(
    bw: __m256i,
    base: *const i32,
    x0: __m256i,
    y0: __m256i,
    x1: __m256i,
    y1: __m256i,
    tx: __m256,
    ty: __m256,
) -> [__m256; N] {
    unsafe {
        let three = _mm256_set1_epi32(3);
        let col = |x: __m256i| {
            _mm256_or_si256(
                _mm256_slli_epi32(_mm256_srli_epi32(x, 2), 4),
                _mm256_and_si256(x, three),
            )
        };
        let row = |y: __m256i| {
            _mm256_or_si256(
                _mm256_slli_epi32(_mm256_mullo_epi32(_mm256_srli_epi32(y, 2), bw), 4),
                _mm256_slli_epi32(_mm256_and_si256(y, three), 2),
            )
        };
        let (c0, c1, r0, r1) = (col(x0), col(x1), row(y0), row(y1));
        // Indices are in range: masked coordinates inside the texture (a
        // byte copy carries 3 bytes of padding for the 4-byte reads).
        let a = _mm256_i32gather_epi32::<SCALE>(base, _mm256_add_epi32(r0, c0));
        let b = _mm256_i32gather_epi32::<SCALE>(base, _mm256_add_epi32(r0, c1));
        let c = _mm256_i32gather_epi32::<SCALE>(base, _mm256_add_epi32(r1, c0));
        let d = _mm256_i32gather_epi32::<SCALE>(base, _mm256_add_epi32(r1, c1));
        let one = _mm256_set1_ps(1.0);
        let (ux, uy) = (_mm256_sub_ps(one, tx), _mm256_sub_ps(one, ty));
        let wa = _mm256_mul_ps(ux, uy);
        let wb = _mm256_mul_ps(tx, uy);
        let wc = _mm256_mul_ps(ux, ty);
        let wd = _mm256_mul_ps(tx, ty);
        let s = _mm256_set1_ps(1.0 / 255.0);
        let byte = _mm256_set1_epi32(255);
        // Channel k of the texels as floats (a variable shift: no closure
        // left un-inlined in the hot loop).
        macro_rules! chan {
            ($t:expr, $k:expr) => {
                _mm256_cvtepi32_ps(_mm256_and_si256(
                    _mm256_srl_epi32($t, _mm_cvtsi32_si128((8 * $k) as i32)),
                    byte,
                ))
            };
        }
        let mut out = [_mm256_setzero_ps(); N];
        for (k, o) in out.iter_mut().enumerate() {
            let v = _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_add_ps(
                        _mm256_mul_ps(chan!(a, k), wa),
                        _mm256_mul_ps(chan!(b, k), wb),
                    ),
                    _mm256_mul_ps(chan!(c, k), wc),
                ),
                _mm256_mul_ps(chan!(d, k), wd),
            );
            let v = _mm256_mul_ps(v, s);
            *o = _mm256_mul_ps(v, v);
        }
        out
    }
}

#[inline]
#[target_feature(enable = "avx2")]
fn clamp01(x: __m256) -> __m256 {
    // f32::clamp(0, 1) for non-NaN inputs.
    _mm256_min_ps(_mm256_max_ps(x, _mm256_setzero_ps()), _mm256_set1_ps(1.0))
}

/// R, G, B lanes stored to eight RGB triples.
#[inline]
#[target_feature(enable = "avx2")]
fn store_triples(c: [__m256; 3], out: &mut [[f32; 3]; 8]) {
    let v = interleave3(c);
    let p = out.as_mut_ptr() as *mut f32;
    // SAFETY: `out` holds 24 contiguous floats.
    unsafe {
        _mm256_storeu_ps(p, v[0]);
        _mm256_storeu_ps(p.add(8), v[1]);
        _mm256_storeu_ps(p.add(16), v[2]);
    }
}

/// R, G, B lanes stored as pixels `i..i + 8` of a planar row (W red
/// values, W green, W blue).
#[inline]
#[target_feature(enable = "avx2")]
fn store_planar(c: [__m256; 3], row: &mut [f32], i: usize) {
    let w = row.len() / 3;
    assert!(i + 8 <= w);
    let p = row.as_mut_ptr();
    // SAFETY: i + 8 <= w, so each channel's 8 floats lie within `row`.
    unsafe {
        _mm256_storeu_ps(p.add(i), c[0]);
        _mm256_storeu_ps(p.add(w + i), c[1]);
        _mm256_storeu_ps(p.add(2 * w + i), c[2]);
    }
}

/// R, G, B lanes to eight RGB triples (24 consecutive floats in three
/// vectors): pure data movement.
#[inline]
#[target_feature(enable = "avx2")]
fn interleave3(c: [__m256; 3]) -> [__m256; 3] {
    // Output vector o, lane l holds float f = 8o + l: pixel f / 3,
    // channel f % 3.
    let idx = |o: usize, ch: usize| {
        let mut a = [0i32; 8];
        for (l, v) in a.iter_mut().enumerate() {
            let f = 8 * o + l;
            if f % 3 == ch {
                *v = (f / 3) as i32;
            }
        }
        // SAFETY: `a` holds eight i32.
        unsafe { _mm256_loadu_si256(a.as_ptr() as *const __m256i) }
    };
    macro_rules! out {
        ($o:expr, $m1:expr, $m2:expr) => {{
            let r = _mm256_permutevar8x32_ps(c[0], idx($o, 0));
            let g = _mm256_permutevar8x32_ps(c[1], idx($o, 1));
            let b = _mm256_permutevar8x32_ps(c[2], idx($o, 2));
            _mm256_blend_ps::<$m2>(_mm256_blend_ps::<$m1>(r, g), b)
        }};
    }
    // Masks: lanes l with (8o + l) % 3 == 1 (green) and == 2 (blue).
    [
        out!(0, 0b1001_0010, 0b0010_0100),
        out!(1, 0b0010_0100, 0b0100_1001),
        out!(2, 0b0100_1001, 0b1001_0010),
    ]
}
