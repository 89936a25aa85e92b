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

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;

use super::raster::{AO_REACH, Bbox, Finish, TableView};
use super::texture::Texture;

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

/// Table albedo at eight table points, as `Scene::table_albedo`; `None`
/// where the group needs the scalar path. `SITE` only makes each caller
/// its own copy, which LLVM then inlines (a single call site), keeping
/// the per-frame constants of a caller's loop in registers
/// (`#[inline(always)]` is not allowed with `#[target_feature]`).
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn table_albedo8<const SITE: u8>(
    t: &TableView<'_>,
    x: __m256,
    y: __m256,
    fp: __m256,
) -> Option<[__m256; 3]> {
    unsafe {
        // Mip level, as Scene::table_albedo: one level for the whole group.
        let sp = &t.splat;
        let texels = _mm256_mul_ps(fp, ld(&sp.texel_per_m));
        let l0 = _mm256_movemask_ps(_mm256_or_ps(
            _mm256_cmp_ps(texels, _mm256_set1_ps(1.5), _CMP_LT_OQ),
            _mm256_cmp_ps(fp, _mm256_setzero_ps(), _CMP_EQ_OQ),
        ));
        let l1 = _mm256_movemask_ps(_mm256_cmp_ps(texels, _mm256_set1_ps(3.0), _CMP_LT_OQ));
        let level = match (l0, l1) {
            (0xFF, _) => 0,
            (0, 0xFF) => 1,
            (0, 0) => 2,
            _ => return None,
        };
        // Lanes with the fine grain (fp < 0.0006); a group may mix them.
        let gm = _mm256_cmp_ps(fp, _mm256_set1_ps(0.0006), _CMP_LT_OQ);
        let grain = _mm256_movemask_ps(gm);
        // texel_per_m / 2^level, cos and sin of the grain angle.
        let (c, s) = (ld(&sp.rot[0]), ld(&sp.rot[1]));
        let u = _mm256_add_ps(_mm256_mul_ps(c, x), _mm256_mul_ps(s, y));
        let v = _mm256_add_ps(_mm256_mul_ps(ld(&sp.rot[2]), x), _mm256_mul_ps(c, y));
        let ksv = ld(&sp.ks[level]);
        let tu = _mm256_mul_ps(_mm256_add_ps(u, ld(&sp.origin[0])), ksv);
        let tv = _mm256_mul_ps(_mm256_add_ps(v, ld(&sp.origin[1])), ksv);
        // Texel coordinates far outside i32 (rays at the horizon): scalar.
        let lim = _mm256_set1_ps(1.6e7);
        let abs = |a: __m256| _mm256_andnot_ps(_mm256_set1_ps(-0.0), a);
        let far = _mm256_or_ps(
            _mm256_cmp_ps(abs(tu), lim, _CMP_NLT_UQ),
            _mm256_cmp_ps(abs(tv), lim, _CMP_NLT_UQ),
        );
        let gx = _mm256_mul_ps(x, _mm256_set1_ps(8000.0));
        let gy = _mm256_mul_ps(y, _mm256_set1_ps(8000.0));
        let far = if grain != 0 {
            _mm256_or_ps(
                far,
                _mm256_and_ps(
                    gm,
                    _mm256_or_ps(
                        _mm256_cmp_ps(abs(gx), lim, _CMP_NLT_UQ),
                        _mm256_cmp_ps(abs(gy), lim, _CMP_NLT_UQ),
                    ),
                ),
            )
        } else {
            far
        };
        if _mm256_movemask_ps(far) != 0 {
            return None;
        }
        let tex = &t.table[level];
        let mut alb =
            sample_wrap_from::<3, 4>(&sp.table_m[level], tex.data.as_ptr() as *const i32, tu, tv);
        if grain != 0 {
            // The grain's first channel as bytes: a quarter of the cache
            // footprint, the same texel values. (Lanes without grain gather
            // too: masked coordinates stay inside the texture.)
            debug_assert!(t.detail_r.len() >= t.detail.data.len() + 3);
            let [d] =
                sample_wrap_from::<1, 1>(&sp.detail_m, t.detail_r.as_ptr() as *const i32, gx, gy);
            let f = _mm256_add_ps(
                _mm256_set1_ps(1.0),
                _mm256_mul_ps(ld(&sp.detail_gain), _mm256_sub_ps(d, _mm256_set1_ps(0.5))),
            );
            for a in &mut alb {
                *a = if grain == 0xFF {
                    _mm256_mul_ps(*a, f)
                } else {
                    _mm256_blendv_ps(*a, _mm256_mul_ps(*a, f), gm)
                };
            }
        }
        Some(alb)
    }
}

/// Irradiance × exposure at eight table points, as `Scene::light` before
/// the per-channel gain.
#[inline]
#[target_feature(enable = "avx2")]
fn light8(t: &TableView<'_>, x: __m256, y: __m256) -> __m256 {
    // Light, as Scene::light.
    let sp = &t.splat;
    let mut dir = ld(&sp.directional);
    if let Some(sh) = t.shadow {
        let bb = &sh.bbox;
        let inside = _mm256_and_ps(
            _mm256_and_ps(
                _mm256_cmp_ps(x, _mm256_set1_ps(bb.x0 - 0.0), _CMP_GT_OQ),
                _mm256_cmp_ps(x, _mm256_set1_ps(bb.x1 + 0.0), _CMP_LT_OQ),
            ),
            _mm256_and_ps(
                _mm256_cmp_ps(y, _mm256_set1_ps(bb.y0 - 0.0), _CMP_GT_OQ),
                _mm256_cmp_ps(y, _mm256_set1_ps(bb.y1 + 0.0), _CMP_LT_OQ),
            ),
        );
        if _mm256_movemask_ps(inside) != 0 {
            let (bx, by) = (sh.b[0] - sh.a[0], sh.b[1] - sh.a[1]);
            let qx = _mm256_sub_ps(x, _mm256_set1_ps(sh.a[0]));
            let qy = _mm256_sub_ps(y, _mm256_set1_ps(sh.a[1]));
            let (bxv, byv) = (_mm256_set1_ps(bx), _mm256_set1_ps(by));
            let den = _mm256_set1_ps((bx * bx + by * by).max(1e-12));
            let tt = clamp01(_mm256_div_ps(
                _mm256_add_ps(_mm256_mul_ps(qx, bxv), _mm256_mul_ps(qy, byv)),
                den,
            ));
            let dx = _mm256_sub_ps(qx, _mm256_mul_ps(tt, bxv));
            let dy = _mm256_sub_ps(qy, _mm256_mul_ps(tt, byv));
            let dist = _mm256_sqrt_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)));
            let sd = _mm256_sub_ps(dist, _mm256_set1_ps(sh.half_width));
            // smoothstep(penumbra, −penumbra, sd)
            let (e0, e1) = (sh.penumbra, -sh.penumbra);
            let st = clamp01(_mm256_div_ps(
                _mm256_sub_ps(sd, _mm256_set1_ps(e0)),
                _mm256_set1_ps(e1 - e0),
            ));
            let ss = _mm256_mul_ps(
                _mm256_mul_ps(st, st),
                _mm256_sub_ps(_mm256_set1_ps(3.0), _mm256_mul_ps(_mm256_set1_ps(2.0), st)),
            );
            let shaded = _mm256_mul_ps(
                dir,
                _mm256_sub_ps(
                    _mm256_set1_ps(1.0),
                    _mm256_mul_ps(_mm256_set1_ps(sh.strength), ss),
                ),
            );
            dir = _mm256_blendv_ps(dir, shaded, inside);
        }
    }
    let hx = _mm256_sub_ps(x, ld(&sp.hotspot[0]));
    let hy = _mm256_sub_ps(y, ld(&sp.hotspot[1]));
    let q = _mm256_add_ps(
        _mm256_set1_ps(1.0),
        _mm256_mul_ps(
            _mm256_add_ps(_mm256_mul_ps(hx, hx), _mm256_mul_ps(hy, hy)),
            ld(&sp.hotspot_inv_r2),
        ),
    );
    let hot = _mm256_add_ps(
        _mm256_set1_ps(1.0),
        _mm256_div_ps(ld(&sp.hotspot_gain), _mm256_mul_ps(q, q)),
    );
    _mm256_mul_ps(_mm256_add_ps(ld(&sp.ambient), dir), hot)
}

/// `alb × gain × e` per channel.
#[inline]
#[target_feature(enable = "avx2")]
fn lit(t: &TableView<'_>, alb: [__m256; 3], e: __m256) -> [__m256; 3] {
    std::array::from_fn(|k| {
        let l = _mm256_mul_ps(ld(&t.splat.gain[k]), e);
        _mm256_mul_ps(alb[k], l)
    })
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

/// Linear RGB of the table (albedo × light) at eight table points, as the
/// scalar `Scene::sample_table`, stored as pixels `i..i + 8` of the planar
/// `row`. Returns false, writing nothing, where the group needs the scalar
/// path.
///
/// # Safety
/// The CPU must support AVX2.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn table8(
    t: &TableView<'_>,
    xs: &[f32; 8],
    ys: &[f32; 8],
    fps: &[f32; 8],
    row: &mut [f32],
    i: usize,
) -> bool {
    unsafe {
        let x = _mm256_loadu_ps(xs.as_ptr());
        let y = _mm256_loadu_ps(ys.as_ptr());
        let fp = _mm256_loadu_ps(fps.as_ptr());
        let Some(alb) = table_albedo8::<0>(t, x, y, fp) else {
            return false;
        };
        store_planar(lit(t, alb, light8(t, x, y)), row, i);
        true
    }
}

/// What the bag-interior kernel reads of the tea bag.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BagView<'a> {
    /// Centre x, y and cos, sin of the yaw (world → bag frame).
    pub frame: [f32; 4],
    pub hl: f32,
    pub hw: f32,
    pub r: f32,
    pub tex: &'a Texture,
    pub texel_per_m: f32,
    /// Contact-shadow offset in the bag frame.
    pub ao_shift: [f32; 2],
    /// The bag's box (x0, y0, x1, y1): contact shadow only inside it.
    pub bbox: [f32; 4],
}

/// Bilinear lookup of all four channels with clamping, as
/// `Texture::sample_clamp`.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn sample_clamp4(tex: &Texture, x: __m256, y: __m256) -> [__m256; 4] {
    unsafe {
        let half = _mm256_set1_ps(0.5);
        let zero = _mm256_setzero_ps();
        let xm = _mm256_set1_ps((tex.w - 1) as f32);
        let ym = _mm256_set1_ps((tex.h - 1) as f32);
        // f32::clamp(0, max) for non-NaN input.
        let x = _mm256_min_ps(_mm256_max_ps(_mm256_sub_ps(x, half), zero), xm);
        let y = _mm256_min_ps(_mm256_max_ps(_mm256_sub_ps(y, half), zero), ym);
        let (x0, tx) = floor_frac(x);
        let (y0, ty) = floor_frac(y);
        let one_i = _mm256_set1_epi32(1);
        let x1 = _mm256_min_epi32(
            _mm256_add_epi32(x0, one_i),
            _mm256_set1_epi32((tex.w - 1) as i32),
        );
        let y1 = _mm256_min_epi32(
            _mm256_add_epi32(y0, one_i),
            _mm256_set1_epi32((tex.h - 1) as i32),
        );
        gather_blend::<4, 4>(
            _mm256_set1_epi32((tex.w >> 2) as i32),
            tex.data.as_ptr() as *const i32,
            x0,
            y0,
            x1,
            y1,
            tx,
            ty,
        )
    }
}

/// Linear RGB at eight points farther than a footprint from the tea bag's
/// outline, all inside or all outside it, with no shape above the bag near
/// them: as the scalar `Scene::sample` there — bag paper over the table, or
/// the table in the bag's contact shadow, times the light. Outside lanes
/// are only taken with `ring_ok` (the caller found no string, tag or
/// distractor near the group). With `mixed` (the sub-samples of a pixel on
/// the outline, where the footprint only picks texture detail) each lane
/// takes the bag or the ring by the sign of its distance, as the scalar
/// code does. Returns false where the group needs the scalar path.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn bag8(
    t: &TableView<'_>,
    b: &BagView<'_>,
    ring_ok: bool,
    mixed: bool,
    xs: &[f32; 8],
    ys: &[f32; 8],
    fps: &[f32; 8],
    out: &mut [[f32; 3]; 8],
) -> bool {
    unsafe {
        let x = _mm256_loadu_ps(xs.as_ptr());
        let y = _mm256_loadu_ps(ys.as_ptr());
        let fp = _mm256_loadu_ps(fps.as_ptr());
        let Some(c) = bag_lanes::<10>(t, b, ring_ok, mixed, x, y, fp) else {
            return false;
        };
        store_triples(c, out);
        true
    }
}

/// [`bag8`] on lanes in registers, returning the R, G, B lanes (`None`:
/// false). `SITE` gives each caller its own copy (see [`table_albedo8`]).
///
/// # Safety
/// The CPU must support AVX2.
#[inline]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn bag_lanes<const SITE: u8>(
    t: &TableView<'_>,
    b: &BagView<'_>,
    ring_ok: bool,
    mixed: bool,
    x: __m256,
    y: __m256,
    fp: __m256,
) -> Option<[__m256; 3]> {
    unsafe {
        let [fcx, fcy, fc, fs] = b.frame.map(|v| _mm256_set1_ps(v));
        let (dx, dy) = (_mm256_sub_ps(x, fcx), _mm256_sub_ps(y, fcy));
        let lx = _mm256_add_ps(_mm256_mul_ps(fc, dx), _mm256_mul_ps(fs, dy));
        let ly = _mm256_add_ps(
            _mm256_mul_ps(_mm256_set1_ps(-b.frame[3]), dx),
            _mm256_mul_ps(fc, dy),
        );
        // sd_round_rect(lx, ly, hl, hw, r)
        let abs = |a: __m256| _mm256_andnot_ps(_mm256_set1_ps(-0.0), a);
        let zero = _mm256_setzero_ps();
        let qx = _mm256_sub_ps(abs(lx), _mm256_set1_ps(b.hl - b.r));
        let qy = _mm256_sub_ps(abs(ly), _mm256_set1_ps(b.hw - b.r));
        let (ox, oy) = (_mm256_max_ps(qx, zero), _mm256_max_ps(qy, zero));
        let sd = _mm256_sub_ps(
            _mm256_add_ps(
                _mm256_sqrt_ps(_mm256_add_ps(_mm256_mul_ps(ox, ox), _mm256_mul_ps(oy, oy))),
                _mm256_min_ps(_mm256_max_ps(qx, qy), zero),
            ),
            _mm256_set1_ps(b.r),
        );
        let inside = _mm256_cmp_ps(sd, zero, _CMP_LT_OQ);
        let (take_in, take_out) = if mixed {
            // Sub-samples of an outline pixel: each lane is bag or ring.
            if !ring_ok {
                return None;
            }
            let m = _mm256_movemask_ps(inside);
            (m != 0, m != 0xFF)
        } else {
            // Inside (sd < 0) and no edge within the footprint (|sd| >= fp),
            // or all outside and clear of the outline.
            let deep = _mm256_and_ps(inside, _mm256_cmp_ps(abs(sd), fp, _CMP_GE_OQ));
            if _mm256_movemask_ps(deep) == 0xFF {
                (true, false)
            } else if ring_ok && _mm256_movemask_ps(_mm256_cmp_ps(sd, fp, _CMP_GE_OQ)) == 0xFF {
                (false, true)
            } else {
                return None;
            }
        };
        let tab = table_albedo8::<SITE>(t, x, y, fp)?;
        let one = _mm256_set1_ps(1.0);
        let col_out = if take_out {
            // Contact shadow where the bag's box (widened by fp) holds the point.
            let inbox = _mm256_and_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps(x, _mm256_sub_ps(_mm256_set1_ps(b.bbox[0]), fp), _CMP_GT_OQ),
                    _mm256_cmp_ps(x, _mm256_add_ps(_mm256_set1_ps(b.bbox[2]), fp), _CMP_LT_OQ),
                ),
                _mm256_and_ps(
                    _mm256_cmp_ps(y, _mm256_sub_ps(_mm256_set1_ps(b.bbox[1]), fp), _CMP_GT_OQ),
                    _mm256_cmp_ps(y, _mm256_add_ps(_mm256_set1_ps(b.bbox[3]), fp), _CMP_LT_OQ),
                ),
            );
            let sx = _mm256_sub_ps(lx, _mm256_set1_ps(b.ao_shift[0]));
            let sy = _mm256_sub_ps(ly, _mm256_set1_ps(b.ao_shift[1]));
            let qx = _mm256_sub_ps(abs(sx), _mm256_set1_ps(b.hl - b.r));
            let qy = _mm256_sub_ps(abs(sy), _mm256_set1_ps(b.hw - b.r));
            let (ox, oy) = (_mm256_max_ps(qx, zero), _mm256_max_ps(qy, zero));
            let sds = _mm256_sub_ps(
                _mm256_add_ps(
                    _mm256_sqrt_ps(_mm256_add_ps(_mm256_mul_ps(ox, ox), _mm256_mul_ps(oy, oy))),
                    _mm256_min_ps(_mm256_max_ps(qx, qy), zero),
                ),
                _mm256_set1_ps(b.r),
            );
            let one = _mm256_set1_ps(1.0);
            // soft_exp_neg(sds.max(0) / 0.0012)
            let xe = _mm256_div_ps(_mm256_max_ps(sds, zero), _mm256_set1_ps(0.0012));
            let q = _mm256_add_ps(
                one,
                _mm256_mul_ps(_mm256_set1_ps(0.25), _mm256_max_ps(xe, zero)),
            );
            let q2 = _mm256_mul_ps(q, q);
            let soft = _mm256_div_ps(one, _mm256_mul_ps(q2, q2));
            // smoothstep(0, 0.0006, sd)
            let st = clamp01(_mm256_div_ps(
                _mm256_sub_ps(sd, zero),
                _mm256_set1_ps(0.0006f32 - 0.0),
            ));
            let ss = _mm256_mul_ps(
                _mm256_mul_ps(st, st),
                _mm256_sub_ps(_mm256_set1_ps(3.0), _mm256_mul_ps(_mm256_set1_ps(2.0), st)),
            );
            let half = _mm256_set1_ps(0.5);
            let ao = _mm256_sub_ps(
                one,
                _mm256_mul_ps(
                    _mm256_mul_ps(_mm256_set1_ps(0.45), soft),
                    _mm256_add_ps(half, _mm256_mul_ps(half, ss)),
                ),
            );
            let ao = _mm256_blendv_ps(one, ao, inbox);
            tab.map(|c| _mm256_mul_ps(c, ao))
        } else {
            tab
        };
        let col = if take_in {
            let k = _mm256_set1_ps(b.texel_per_m);
            let u = _mm256_mul_ps(_mm256_add_ps(lx, _mm256_set1_ps(b.hl)), k);
            let v = _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(b.hw), ly), k);
            let bag = sample_clamp4(b.tex, u, v);
            let tr = bag[3];
            let otr = _mm256_sub_ps(one, tr);
            let col_in: [__m256; 3] = std::array::from_fn(|c| {
                _mm256_add_ps(_mm256_mul_ps(bag[c], otr), _mm256_mul_ps(tab[c], tr))
            });
            if take_out {
                std::array::from_fn(|c| _mm256_blendv_ps(col_out[c], col_in[c], inside))
            } else {
                col_in
            }
        } else {
            col_out
        };
        Some(lit(t, col, light8(t, x, y)))
    }
}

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

/// Camera pose for [`hit8`]: rotation rows, centre, pixel footprint factor.
#[derive(Debug, Clone, Copy)]
pub(crate) struct HitPose {
    pub rm: [[f32; 3]; 3],
    pub c: [f32; 3],
    pub pix: f32,
}

/// Table hits of eight pixel rays (x, y, 1), as the scalar `hit` closure of
/// the pixel loop: table point and footprint per lane, NaN where the ray
/// misses the table. Returns whether all eight hit, and the lanes' bounding
/// box and largest footprint (over the lanes that hit).
///
/// # Safety
/// The CPU must support AVX2; the slices hold at least 8 entries; the
/// camera is above the table (`c[2] > 0`).
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn hit8(
    p: &HitPose,
    rx: &[f32],
    ry: &[f32],
    xs: &mut [f32],
    ys: &mut [f32],
    fps: &mut [f32],
) -> (bool, [f32; 4], f32) {
    assert!(rx.len() >= 8 && ry.len() >= 8 && xs.len() >= 8 && ys.len() >= 8 && fps.len() >= 8);
    unsafe {
        let x = _mm256_loadu_ps(rx.as_ptr());
        let y = _mm256_loadu_ps(ry.as_ptr());
        let (hitm, hx, hy, fp) = hit_lanes(p, x, y);
        let nan = _mm256_set1_ps(f32::NAN);
        _mm256_storeu_ps(xs.as_mut_ptr(), _mm256_blendv_ps(nan, hx, hitm));
        _mm256_storeu_ps(ys.as_mut_ptr(), _mm256_blendv_ps(nan, hy, hitm));
        _mm256_storeu_ps(fps.as_mut_ptr(), _mm256_blendv_ps(nan, fp, hitm));
        let all = _mm256_movemask_ps(hitm) == 0xFF;
        let inf = _mm256_set1_ps(f32::INFINITY);
        let ninf = _mm256_set1_ps(f32::NEG_INFINITY);
        let lo_x = _mm256_blendv_ps(inf, hx, hitm);
        let lo_y = _mm256_blendv_ps(inf, hy, hitm);
        let hi_x = _mm256_blendv_ps(ninf, hx, hitm);
        let hi_y = _mm256_blendv_ps(ninf, hy, hitm);
        let hi_f = _mm256_blendv_ps(_mm256_setzero_ps(), fp, hitm);
        let hmin = |v: __m256| {
            let h = _mm_min_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
            let h = _mm_min_ps(h, _mm_movehl_ps(h, h));
            _mm_cvtss_f32(_mm_min_ss(h, _mm_shuffle_ps(h, h, 1)))
        };
        let hmax = |v: __m256| {
            let h = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
            let h = _mm_max_ps(h, _mm_movehl_ps(h, h));
            _mm_cvtss_f32(_mm_max_ss(h, _mm_shuffle_ps(h, h, 1)))
        };
        (
            all,
            [hmin(lo_x), hmin(lo_y), hmax(hi_x), hmax(hi_y)],
            hmax(hi_f),
        )
    }
}

/// The table hits of eight rays (x, y, 1), as the scalar `hit` closure:
/// the mask of lanes that hit, their table points and footprints (those
/// lanes only are meaningful).
#[inline]
#[target_feature(enable = "avx2")]
fn hit_lanes(p: &HitPose, x: __m256, y: __m256) -> (__m256, __m256, __m256, __m256) {
    let m = |r: usize| {
        _mm256_add_ps(
            _mm256_add_ps(
                _mm256_mul_ps(_mm256_set1_ps(p.rm[r][0]), x),
                _mm256_mul_ps(_mm256_set1_ps(p.rm[r][1]), y),
            ),
            _mm256_set1_ps(p.rm[r][2]),
        )
    };
    let (dx, dy, dz) = (m(0), m(1), m(2));
    // The scalar test is `dz >= -1e-6` → miss; NaN counts as a hit there.
    let hitm = _mm256_cmp_ps(dz, _mm256_set1_ps(-1e-6), _CMP_NGE_UQ);
    let s = _mm256_div_ps(_mm256_set1_ps(-p.c[2]), dz);
    let hx = _mm256_add_ps(_mm256_set1_ps(p.c[0]), _mm256_mul_ps(s, dx));
    let hy = _mm256_add_ps(_mm256_set1_ps(p.c[1]), _mm256_mul_ps(s, dy));
    let len2 = _mm256_add_ps(
        _mm256_add_ps(_mm256_mul_ps(x, x), _mm256_mul_ps(y, y)),
        _mm256_set1_ps(1.0),
    );
    let neg_dz = _mm256_xor_ps(dz, _mm256_set1_ps(-0.0));
    let fp = _mm256_div_ps(
        _mm256_mul_ps(_mm256_mul_ps(s, _mm256_set1_ps(p.pix)), len2),
        neg_dz,
    );
    (hitm, hx, hy, fp)
}

/// The table-only path for a run of whole groups of eight pixels at the
/// start of `row` (rays `rx`, `ry`, as many as `row`): hits as [`hit8`],
/// then [`table8`] while every lane of a group hits the table and lies
/// outside the scene's shapes box, or else outside each of the boxes it is
/// the union of, widened by its own footprint plus the contact-shadow
/// reach. Such a point is outside every shape's box as `Scene::albedo`
/// tests it (float subtraction rounds monotonically; inside the string's
/// box only the tag's and the cord's matter, both in the list), so
/// `Scene::sample` there is exactly the table's colour with no edge near:
/// the pixels equal the scalar path's. A group outside every box but the
/// tea bag's (`bag`, present for a tea-bag scene) takes [`bag8`]'s kernel
/// with the ring allowed, as the per-span code would: per lane nothing
/// lies above the bag, and no string, tag or distractor is within reach.
/// Stops at the first group that does not qualify (or needs the scalar
/// code) and returns how many pixels it wrote, a multiple of 8; the
/// caller renders the rest.
///
/// One call per run keeps the constants in registers and skips the
/// per-span bounding box reductions and tests.
///
/// # Safety
/// The CPU must support AVX2; the camera is above the table (`p.c[2] > 0`).
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn table_run(
    t: &TableView<'_>,
    bag: Option<&BagView<'_>>,
    p: &HitPose,
    rx: &[f32],
    ry: &[f32],
    row: &mut [f32],
    i0: usize,
) -> usize {
    let n = (row.len() / 3)
        .saturating_sub(i0)
        .min(rx.len())
        .min(ry.len());
    let reach = _mm256_set1_ps(AO_REACH);
    let mut done = 0;
    while done + 8 <= n {
        // SAFETY: `done + 8 <= n`: eight rays at `done` in both slices.
        let (x, y) = unsafe {
            (
                _mm256_loadu_ps(rx.as_ptr().add(done)),
                _mm256_loadu_ps(ry.as_ptr().add(done)),
            )
        };
        let (hitm, hx, hy, fp) = hit_lanes(p, x, y);
        if _mm256_movemask_ps(hitm) != 0xFF {
            break;
        }
        // `Bbox::contains(x, y, fp + AO_REACH)` per lane: of the shapes'
        // union box, and where a lane is in that, of each shape's box.
        let m = _mm256_add_ps(fp, reach);
        let inside = |bb: &Bbox| {
            _mm256_and_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps(hx, _mm256_sub_ps(_mm256_set1_ps(bb.x0), m), _CMP_GT_OQ),
                    _mm256_cmp_ps(hx, _mm256_add_ps(_mm256_set1_ps(bb.x1), m), _CMP_LT_OQ),
                ),
                _mm256_and_ps(
                    _mm256_cmp_ps(hy, _mm256_sub_ps(_mm256_set1_ps(bb.y0), m), _CMP_GT_OQ),
                    _mm256_cmp_ps(hy, _mm256_add_ps(_mm256_set1_ps(bb.y1), m), _CMP_LT_OQ),
                ),
            )
        };
        if _mm256_movemask_ps(inside(&t.shapes_bbox)) != 0 {
            if t.shape_boxes
                .iter()
                .any(|b| _mm256_movemask_ps(inside(b)) != 0)
            {
                break;
            }
            if let Some(bb) = &t.bag_bbox
                && _mm256_movemask_ps(inside(bb)) != 0
            {
                // Near the tea bag only: its kernel, as the per-span code
                // runs it there (nothing above, ring allowed: no string,
                // tag or distractor within reach of any lane).
                // SAFETY: AVX2 as the caller promises.
                let Some(c) =
                    bag.and_then(|b| unsafe { bag_lanes::<11>(t, b, true, false, hx, hy, fp) })
                else {
                    break;
                };
                store_planar(c, row, i0 + done);
                done += 8;
                continue;
            }
        }
        // SAFETY: AVX2 as the caller promises.
        let Some(alb) = (unsafe { table_albedo8::<2>(t, hx, hy, fp) }) else {
            break;
        };
        store_planar(lit(t, alb, light8(t, hx, hy)), row, i0 + done);
        done += 8;
    }
    done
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
                assert_eq!(*g, super::super::texture::hash64(*x));
            }
        }
    }
}
