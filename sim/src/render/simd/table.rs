//! The table-only kernels, and the table hits of eight pixel rays.

use std::arch::x86_64::*;

use super::super::geom::Bbox;
use super::super::view::{AO_REACH, BagView, TableView};
use super::bag::bag_lanes;
use super::{clamp01, ld, sample_wrap_from, store_planar};

/// Table albedo at eight table points, as `Scene::table_albedo`; `None`
/// where the group needs the scalar path. `SITE` only makes each caller
/// its own copy, which LLVM then inlines (a single call site), keeping
/// the per-frame constants of a caller's loop in registers
/// (`#[inline(always)]` is not allowed with `#[target_feature]`).
#[inline]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn table_albedo8<const SITE: u8>(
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
pub(super) fn light8(t: &TableView<'_>, x: __m256, y: __m256) -> __m256 {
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
pub(super) fn lit(t: &TableView<'_>, alb: [__m256; 3], e: __m256) -> [__m256; 3] {
    std::array::from_fn(|k| {
        let l = _mm256_mul_ps(ld(&t.splat.gain[k]), e);
        _mm256_mul_ps(alb[k], l)
    })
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
