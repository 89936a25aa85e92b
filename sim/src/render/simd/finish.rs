//! The sensor stage (vignetting, noise, sRGB), eight pixels at a time.

use std::arch::x86_64::*;

use super::super::view::Finish;

/// [`finish8`] over the whole groups of eight at the start of a row
/// (`base`: the row's first image index); returns how many pixels it did.
/// One call per row lets the compiler keep the per-frame constants in
/// registers across the groups instead of re-broadcasting them per group.
///
/// `rgb` is planar: the row's R values, then its G, then its B.
///
/// # Safety
/// The CPU must support AVX2; `rgb` holds three floats per entry of `r2`,
/// `out` three bytes.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn finish_row(
    f: &Finish<'_>,
    base: usize,
    rgb: &[f32],
    r2: &[f32],
    out: &mut [u8],
) -> usize {
    let n = r2.len();
    let (r, gb) = rgb.split_at(n);
    let (g, b) = gb.split_at(n);
    let mut i0 = 0;
    while i0 + 8 <= n {
        // SAFETY: AVX2 as the caller promises; the slices hold 8 entries.
        unsafe {
            finish8(
                f,
                base + i0,
                [&r[i0..i0 + 8], &g[i0..i0 + 8], &b[i0..i0 + 8]],
                &r2[i0..i0 + 8],
                &mut out[3 * i0..3 * i0 + 24],
            )
        };
        i0 += 8;
    }
    i0
}

/// The sensor stage for eight consecutive pixels starting at image index
/// `base`, as the scalar `Finish::pixel` (bit-identical).
///
/// # Safety
/// The CPU must support AVX2; `rgb` (R, G and B values) and `r2` hold 8
/// entries, `out` 24 bytes.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn finish8(f: &Finish<'_>, base: usize, rgb: [&[f32]; 3], r2: &[f32], out: &mut [u8]) {
    assert!(rgb.iter().all(|c| c.len() >= 8) && r2.len() >= 8 && out.len() >= 24);
    unsafe {
        // hash64(seed ^ index) for the eight pixels, two vectors of four
        // 64-bit lanes, then split into low and high 32-bit halves.
        let seed = _mm256_set1_epi64x(f.noise_seed as i64);
        let b0 = base as i64;
        let ha = hash64x4(_mm256_xor_si256(
            seed,
            _mm256_set_epi64x(b0 + 3, b0 + 2, b0 + 1, b0),
        ));
        let hb = hash64x4(_mm256_xor_si256(
            seed,
            _mm256_set_epi64x(b0 + 7, b0 + 6, b0 + 5, b0 + 4),
        ));
        let split = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
        let pa = _mm256_permutevar8x32_epi32(ha, split);
        let pb = _mm256_permutevar8x32_epi32(hb, split);
        let lo = _mm256_permute2x128_si256::<0x20>(pa, pb);
        let hi = _mm256_permute2x128_si256::<0x31>(pa, pb);
        let m16 = _mm256_set1_epi32(0xFFFF);
        let k = _mm256_set1_ps(1.0 / 65536.0);
        let field = |x: __m256i| _mm256_mul_ps(_mm256_cvtepi32_ps(x), k);
        let u0 = field(_mm256_and_si256(lo, m16));
        let u16 = field(_mm256_srli_epi32(lo, 16));
        let u32 = field(_mm256_and_si256(hi, m16));
        let u48 = field(_mm256_srli_epi32(hi, 16));
        let one = _mm256_set1_ps(1.0);
        let half = _mm256_set1_ps(0.5);
        let common = _mm256_mul_ps(
            _mm256_set1_ps(0.85),
            _mm256_sub_ps(_mm256_add_ps(u0, u16), one),
        );
        let (cr, cb) = (_mm256_sub_ps(u32, half), _mm256_sub_ps(u48, half));
        let tri = [
            _mm256_add_ps(common, _mm256_mul_ps(half, cr)),
            _mm256_sub_ps(
                common,
                _mm256_mul_ps(_mm256_set1_ps(0.25), _mm256_add_ps(cr, cb)),
            ),
            _mm256_add_ps(common, _mm256_mul_ps(half, cb)),
        ];
        let zero = _mm256_setzero_ps();
        let v = _mm256_max_ps(
            _mm256_sub_ps(
                one,
                _mm256_mul_ps(_mm256_set1_ps(f.vig), _mm256_loadu_ps(r2.as_ptr())),
            ),
            zero,
        );
        // Each channel holds at least 8 floats (asserted above).
        let c = rgb.map(|c| _mm256_loadu_ps(c.as_ptr()));
        let lum = _mm256_mul_ps(
            _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_mul_ps(_mm256_set1_ps(0.3), c[0]),
                    _mm256_mul_ps(_mm256_set1_ps(0.59), c[1]),
                ),
                _mm256_mul_ps(_mm256_set1_ps(0.11), c[2]),
            ),
            v,
        );
        let sigma = _mm256_mul_ps(
            _mm256_add_ps(
                _mm256_set1_ps(f.read_noise),
                _mm256_mul_ps(
                    _mm256_set1_ps(f.shot_noise),
                    _mm256_sqrt_ps(_mm256_max_ps(lum, zero)),
                ),
            ),
            _mm256_set1_ps(2.449),
        );
        let scale = _mm256_set1_ps((f.lut32.len() - 1) as f32);
        let mut px = [_mm256_setzero_si256(); 3];
        for k in 0..3 {
            let s = _mm256_max_ps(_mm256_mul_ps(c[k], v), zero);
            let val = _mm256_add_ps(s, _mm256_mul_ps(sigma, tri[k]));
            // clamp(0, 1); max first so that NaN becomes 0, as `NaN as usize`.
            let cl = _mm256_min_ps(_mm256_max_ps(val, zero), one);
            let idx = _mm256_cvttps_epi32(_mm256_mul_ps(cl, scale));
            // Indices lie in 0..=len-1 (cl in [0, 1]).
            px[k] = _mm256_i32gather_epi32::<4>(f.lut32.as_ptr(), idx);
        }
        // Bytes 0..=255: pack R, G, B of each pixel into one dword, squeeze
        // out the fourth bytes within each 128-bit half, then move the two
        // halves' 12 bytes together.
        let rgbx = _mm256_or_si256(
            _mm256_or_si256(px[0], _mm256_slli_epi32(px[1], 8)),
            _mm256_slli_epi32(px[2], 16),
        );
        let packed = _mm256_shuffle_epi8(
            rgbx,
            _mm256_setr_epi8(
                0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1, 0, 1, 2, 4, 5, 6, 8, 9, 10,
                12, 13, 14, -1, -1, -1, -1,
            ),
        );
        let bytes = _mm256_permutevar8x32_epi32(packed, _mm256_setr_epi32(0, 1, 2, 4, 5, 6, 3, 7));
        let o = out.as_mut_ptr();
        // `out` holds at least 24 bytes (asserted above).
        _mm_storeu_si128(o as *mut __m128i, _mm256_castsi256_si128(bytes));
        _mm_storel_epi64(
            o.add(16) as *mut __m128i,
            _mm256_extracti128_si256::<1>(bytes),
        );
    }
}

/// 64-bit wrapping multiply by a constant, per lane (AVX2 has only
/// 32 × 32 → 64 multiplies).
#[inline]
#[target_feature(enable = "avx2")]
fn mul64(a: __m256i, k: u64) -> __m256i {
    let kl = _mm256_set1_epi64x(k as u32 as i64);
    let kh = _mm256_set1_epi64x((k >> 32) as i64);
    let lo = _mm256_mul_epu32(a, kl);
    let cross = _mm256_add_epi64(
        _mm256_mul_epu32(_mm256_srli_epi64(a, 32), kl),
        _mm256_mul_epu32(a, kh),
    );
    _mm256_add_epi64(lo, _mm256_slli_epi64(cross, 32))
}

/// `texture::hash64` (SplitMix64) on four 64-bit lanes.
#[inline]
#[target_feature(enable = "avx2")]
fn hash64x4(x: __m256i) -> __m256i {
    let x = _mm256_add_epi64(x, _mm256_set1_epi64x(0x9E37_79B9_7F4A_7C15_u64 as i64));
    let x = mul64(
        _mm256_xor_si256(x, _mm256_srli_epi64(x, 30)),
        0xBF58_476D_1CE4_E5B9,
    );
    let x = mul64(
        _mm256_xor_si256(x, _mm256_srli_epi64(x, 27)),
        0x94D0_49BB_1331_11EB,
    );
    _mm256_xor_si256(x, _mm256_srli_epi64(x, 31))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash64x4_matches_scalar() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let xs = [
            0u64,
            1,
            0xFFFF_FFFF,
            u64::MAX,
            0x1234_5678_9ABC_DEF0,
            77,
            1 << 40,
            3,
        ];
        for c in xs.chunks(4) {
            // SAFETY: AVX2 checked above; the array holds 4 u64.
            let got: [u64; 4] = unsafe {
                let v = hash64x4(_mm256_loadu_si256(c.as_ptr() as *const __m256i));
                std::mem::transmute(v)
            };
            for (g, x) in got.iter().zip(c) {
                assert_eq!(*g, super::super::super::texture::hash64(*x));
            }
        }
    }
}
