//! The tea bag's interior and outline, eight points at a time.

use std::arch::x86_64::*;

use super::super::texture::Texture;
use super::super::view::{BagView, TableView};
use super::table::{light8, lit, table_albedo8};
use super::{clamp01, floor_frac, gather_blend, store_triples};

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
pub(super) unsafe fn bag_lanes<const SITE: u8>(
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
        let abs = |a: __m256| _mm256_andnot_ps(_mm256_set1_ps(-0.0), a);
        let zero = _mm256_setzero_ps();
        let sd = sd_bag8(b, lx, ly);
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
            contact_shadow(b, x, y, lx, ly, sd, fp, tab)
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

/// `sd_round_rect(lx, ly, hl, hw, r)` of the bag's outline, the scalar
/// function's operations in its order.
#[inline]
#[target_feature(enable = "avx2")]
fn sd_bag8(b: &BagView<'_>, lx: __m256, ly: __m256) -> __m256 {
    let abs = |a: __m256| _mm256_andnot_ps(_mm256_set1_ps(-0.0), a);
    let zero = _mm256_setzero_ps();
    let qx = _mm256_sub_ps(abs(lx), _mm256_set1_ps(b.hl - b.r));
    let qy = _mm256_sub_ps(abs(ly), _mm256_set1_ps(b.hw - b.r));
    let (ox, oy) = (_mm256_max_ps(qx, zero), _mm256_max_ps(qy, zero));
    _mm256_sub_ps(
        _mm256_add_ps(
            _mm256_sqrt_ps(_mm256_add_ps(_mm256_mul_ps(ox, ox), _mm256_mul_ps(oy, oy))),
            _mm256_min_ps(_mm256_max_ps(qx, qy), zero),
        ),
        _mm256_set1_ps(b.r),
    )
}

/// The table's albedo `tab` darkened by the bag's contact shadow at points
/// outside the bag (distance `sd` to its outline), as the scalar
/// `Scene::albedo`: only where the bag's box, widened by `fp`, holds the
/// point.
#[inline]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn contact_shadow(
    b: &BagView<'_>,
    x: __m256,
    y: __m256,
    lx: __m256,
    ly: __m256,
    sd: __m256,
    fp: __m256,
    tab: [__m256; 3],
) -> [__m256; 3] {
    let zero = _mm256_setzero_ps();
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
    let sds = sd_bag8(b, sx, sy);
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
}
