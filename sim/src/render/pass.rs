//! The pass: inverse projection of every pixel onto the table plane.
//!
//! Per pixel: one precomputed camera ray (distortion already inverted), one
//! rotation, one ray–plane intersection, then the scene is evaluated at the
//! hit point (signed distances of a handful of shapes, bilinear texture
//! lookups). Pixels whose footprint straddles a shape boundary are
//! supersampled 4 × 4, which anti-aliases edges with 1/16-pixel coverage
//! resolution while interior pixels cost one sample.
//!
//! Speed: rows are walked in spans of 8 pixels. A span whose footprint
//! meets no shape's box sees only the table; a span deep inside the tea
//! bag, or in its contact-shadow ring with nothing else near, sees only the
//! bag. Those spans (most of a frame) and the sensor stage run in AVX2
//! kernels ([`super::simd`]) that repeat the scalar arithmetic operation
//! for operation, so images do not depend on the CPU; everything else
//! takes the scalar path. Runs of table-only spans, tested lane by lane
//! against the union of the shapes' boxes, go through one fused kernel
//! call per run ([`super::simd::table_run`]).

use nalgebra::Isometry3;

use super::camera_model::Intrinsics;
use super::compile::Scene;
use super::geom::{Bbox, scale3, sd_round_rect};
use super::objects::{BagGeom, ReliefGeom};
#[cfg(target_arch = "x86_64")]
use super::simd::{self, HitPose};
#[cfg(target_arch = "x86_64")]
use super::view::{BagView, TableView};

/// The camera's precomputed rays, shared by every pass of a frame.
#[derive(Clone, Copy)]
pub(super) struct Rays<'a> {
    /// The centre rays' x and y, contiguous (for SIMD loads).
    pub(super) rx: &'a [f32],
    pub(super) ry: &'a [f32],
    /// Ray (x, y) through each pixel centre and its squared radius.
    pub(super) centers: &'a [[f32; 3]],
    /// Rays through pixel corners, (W+1) × (H+1), for supersampling.
    pub(super) corners: &'a [[f32; 2]],
    /// World footprint per unit distance of one pixel.
    pub(super) pix: f32,
    pub(super) k: Intrinsics,
}

/// Pixel `i` of a planar row (W red values, W green, W blue) set to `c`.
#[inline(always)]
pub(super) fn put(row: &mut [f32], i: usize, c: [f32; 3]) {
    let w = row.len() / 3;
    row[i] = c[0];
    row[w + i] = c[1];
    row[2 * w + i] = c[2];
}

/// One pass over all pixels from one pose: each row's linear RGB is built
/// in `row` (planar, see [`put`]) and handed to `on_row(row_index, row)`.
///
/// Dispatches to a copy of [`render_pass_impl`] compiled for AVX2 where the
/// CPU has it (floor without a branch, three-operand SIMD): the same IEEE
/// operations in the same order (rustc never fuses a multiply and an add),
/// so the pixels are bit-identical to the baseline x86-64 build.
pub(super) fn render_pass(
    simd: bool,
    rays: &Rays<'_>,
    scene: &Scene,
    pose: &Isometry3<f64>,
    rows: std::ops::Range<usize>,
    row: &mut [f32],
    on_row: impl FnMut(usize, &[f32]),
) {
    // The kernels see the table plane only: a bag with a height field
    // takes the scalar path.
    #[cfg(target_arch = "x86_64")]
    if simd && scene.relief_bag().is_none() && std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { render_pass_avx2(rays, scene, pose, rows, row, on_row) };
        return;
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = simd;
    render_pass_impl::<false>(rays, scene, pose, rows, row, on_row);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn render_pass_avx2(
    rays: &Rays<'_>,
    scene: &Scene,
    pose: &Isometry3<f64>,
    rows: std::ops::Range<usize>,
    row: &mut [f32],
    on_row: impl FnMut(usize, &[f32]),
) {
    render_pass_impl::<true>(rays, scene, pose, rows, row, on_row);
}

/// Pixels per span: spans whose footprint on the table meets no shape
/// take the table-only path.
const SPAN: usize = 8;
/// Sub-sample offsets within a pixel (4 × 4 supersampling).
const SUB: [f32; 4] = [0.125, 0.375, 0.625, 0.875];
/// Where a ray misses the table.
const BACKGROUND: [f32; 3] = [0.05, 0.05, 0.06];

/// One pass's constants: the pose as f32, the rays, the scene's views.
struct Pass<'a> {
    rays: &'a Rays<'a>,
    scene: &'a Scene,
    /// The bag's height field, if it has one.
    relief: Option<(&'a BagGeom, &'a ReliefGeom)>,
    w: usize,
    rm: [[f32; 3]; 3],
    c: [f32; 3],
    #[cfg(target_arch = "x86_64")]
    view: TableView<'a>,
    #[cfg(target_arch = "x86_64")]
    bag_view: Option<BagView<'a>>,
    #[cfg(target_arch = "x86_64")]
    hit_pose: HitPose,
}

/// The table points of one span of pixels (NaN where a ray misses).
struct Span {
    n: usize,
    xs: [f32; SPAN],
    ys: [f32; SPAN],
    fps: [f32; SPAN],
    /// Box of the points that hit, and their largest footprint.
    area: Bbox,
    fp_max: f32,
    all_hit: bool,
}

#[inline(always)]
fn render_pass_impl<const AVX2: bool>(
    rays: &Rays<'_>,
    scene: &Scene,
    pose: &Isometry3<f64>,
    rows: std::ops::Range<usize>,
    row: &mut [f32],
    mut on_row: impl FnMut(usize, &[f32]),
) {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let rm: [[f32; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)] as f32));
    let t = pose.translation.vector;
    let c = [t.x as f32, t.y as f32, t.z as f32];
    let pass = Pass {
        rays,
        scene,
        relief: scene.relief_bag(),
        w: rays.k.width as usize,
        rm,
        c,
        #[cfg(target_arch = "x86_64")]
        view: scene.table_view(),
        #[cfg(target_arch = "x86_64")]
        bag_view: scene.bag_view(),
        #[cfg(target_arch = "x86_64")]
        hit_pose: HitPose {
            rm,
            c,
            pix: rays.pix,
        },
    };
    for j in rows {
        pass.row::<AVX2>(j, row);
        on_row(j, row);
    }
}

impl Pass<'_> {
    /// Intersection of the camera ray (x, y, 1) with the table: the point,
    /// the ray parameter and the ray's world z component.
    #[inline(always)]
    fn hit(&self, x: f32, y: f32) -> Option<(f32, f32, f32, f32)> {
        let rm = &self.rm;
        let [cx, cy, cz] = self.c;
        let dx = rm[0][0] * x + rm[0][1] * y + rm[0][2];
        let dy = rm[1][0] * x + rm[1][1] * y + rm[1][2];
        let dz = rm[2][0] * x + rm[2][1] * y + rm[2][2];
        if dz >= -1e-6 || cz <= 0.0 {
            return None;
        }
        let s = -cz / dz;
        let (x0, y0) = (cx + s * dx, cy + s * dy);
        let Some((b, r)) = self.relief else {
            return Some((x0, y0, s, dz));
        };
        // On the paper pillow: the first point, coming down the ray from
        // the pillow's top, where the paper is at or above the ray. At
        // height t the ray is over p0 + t · (dx, dy) / dz; march t down in
        // twelve steps (under a millimetre each: no curl is thinner), then
        // bisect the step that crossed the paper.
        let (vx, vy) = (dx / dz, dy / dz);
        if !b.bbox.contains(x0, y0, r.hmax * (vx.abs() + vy.abs())) {
            return Some((x0, y0, s, dz));
        }
        let above = |t: f32| {
            let (lx, ly) = b.frame.to_local(x0 + t * vx, y0 + t * vy);
            r.height(lx, ly, sd_round_rect(lx, ly, b.hl, b.hw, b.r) < 0.0) >= t
        };
        const STEPS: usize = 12;
        let mut t_up = r.hmax;
        let mut t = 0.0;
        for i in 1..=STEPS {
            let ti = r.hmax * (1.0 - i as f32 / STEPS as f32);
            if above(ti) {
                // Paper at ti, ray above it at t_up: bisect.
                let mut lo = ti;
                for _ in 0..6 {
                    let mid = 0.5 * (lo + t_up);
                    if above(mid) {
                        lo = mid;
                    } else {
                        t_up = mid;
                    }
                }
                t = lo;
                break;
            }
            t_up = ti;
        }
        Some((x0 + t * vx, y0 + t * vy, s, dz))
    }

    /// Whether the pixel whose ray meets the table at (x, y) may see a
    /// lifted bag's silhouette: that lies off the outline by at most the
    /// paper's height on the outline times the ray's slope |p − c| / cz,
    /// so such pixels are supersampled although the table point is
    /// farther than their footprint from the outline.
    #[inline(always)]
    fn near_relief_outline(&self, x: f32, y: f32, fp: f32) -> bool {
        let Some((b, r)) = self.relief else {
            return false;
        };
        let [cx, cy, cz] = self.c;
        let slope = (x - cx).hypot(y - cy) / cz;
        let (lx, ly) = b.frame.to_local(x, y);
        sd_round_rect(lx, ly, b.hl, b.hw, b.r).abs() < fp + r.outline_hmax * slope * 1.1
    }

    /// Row `j` into `row`, span by span.
    #[inline(always)]
    fn row<const AVX2: bool>(&self, j: usize, row: &mut [f32]) {
        let w = self.w;
        let mut next = 0;
        while next < w {
            let i0 = next;
            next += SPAN;
            // A run of spans far from every shape: the fused table kernel.
            #[cfg(target_arch = "x86_64")]
            if AVX2 && self.c[2] > 0.0 && i0 + SPAN <= w {
                let b = j * w;
                // SAFETY: AVX2 is true only in the copy of this loop that
                // `render_pass` runs after detecting AVX2; cz > 0.
                let done = unsafe {
                    simd::table_run(
                        &self.view,
                        self.bag_view.as_ref(),
                        &self.hit_pose,
                        &self.rays.rx[b + i0..b + w],
                        &self.rays.ry[b + i0..b + w],
                        row,
                        i0,
                    )
                };
                if done > 0 {
                    next = i0 + done;
                    continue;
                }
            }
            let s = self.span::<AVX2>(j, i0, SPAN.min(w - i0));
            if s.all_hit && self.scene.only_table(&s.area, s.fp_max) {
                self.table_span::<AVX2>(&s, row, i0);
                continue;
            }
            if self.bag_span::<AVX2>(&s, row, i0) {
                continue;
            }
            for k in 0..s.n {
                let c = self.pixel::<AVX2>(j, i0 + k, s.xs[k], s.ys[k], s.fps[k]);
                put(row, i0 + k, c);
            }
        }
    }

    /// The table points of pixels `i0..i0 + n` of row `j`.
    #[inline(always)]
    fn span<const AVX2: bool>(&self, j: usize, i0: usize, n: usize) -> Span {
        let w = self.w;
        let mut s = Span {
            n,
            xs: [0.0; SPAN],
            ys: [0.0; SPAN],
            fps: [0.0; SPAN],
            area: Bbox::EMPTY,
            fp_max: 0.0,
            all_hit: true,
        };
        #[allow(unused_mut)]
        let mut k_hit = 0;
        #[cfg(target_arch = "x86_64")]
        if AVX2 && self.c[2] > 0.0 {
            while k_hit + 8 <= n {
                let b = j * w + i0 + k_hit;
                // SAFETY: AVX2 is true only in the copy of this loop that
                // `render_pass` runs after detecting AVX2; cz > 0.
                let (all, bb, fpm) = unsafe {
                    simd::hit8(
                        &self.hit_pose,
                        &self.rays.rx[b..b + 8],
                        &self.rays.ry[b..b + 8],
                        &mut s.xs[k_hit..k_hit + 8],
                        &mut s.ys[k_hit..k_hit + 8],
                        &mut s.fps[k_hit..k_hit + 8],
                    )
                };
                s.all_hit &= all;
                s.area.x0 = s.area.x0.min(bb[0]);
                s.area.y0 = s.area.y0.min(bb[1]);
                s.area.x1 = s.area.x1.max(bb[2]);
                s.area.y1 = s.area.y1.max(bb[3]);
                s.fp_max = s.fp_max.max(fpm);
                k_hit += 8;
            }
        }
        for k in k_hit..n {
            let c = self.rays.centers[j * w + i0 + k];
            match self.hit(c[0], c[1]) {
                Some((x, y, t, dz)) => {
                    let len2 = c[0] * c[0] + c[1] * c[1] + 1.0;
                    let fp = t * self.rays.pix * len2 / -dz;
                    (s.xs[k], s.ys[k], s.fps[k]) = (x, y, fp);
                    // Plain compares: f32::min/max's NaN handling
                    // cost a tenth of the frame here.
                    if x < s.area.x0 {
                        s.area.x0 = x;
                    }
                    if x > s.area.x1 {
                        s.area.x1 = x;
                    }
                    if y < s.area.y0 {
                        s.area.y0 = y;
                    }
                    if y > s.area.y1 {
                        s.area.y1 = y;
                    }
                    if fp > s.fp_max {
                        s.fp_max = fp;
                    }
                }
                None => {
                    (s.xs[k], s.ys[k], s.fps[k]) = (f32::NAN, f32::NAN, f32::NAN);
                    s.all_hit = false;
                }
            }
        }
        s
    }

    /// A span that sees only the table.
    #[inline(always)]
    fn table_span<const AVX2: bool>(&self, s: &Span, row: &mut [f32], i0: usize) {
        #[allow(unused_mut)]
        let mut k0 = 0;
        // SPAN is 8: one group, written straight into the row.
        #[cfg(target_arch = "x86_64")]
        if AVX2 && s.n == 8 {
            // SAFETY: AVX2 is true only in the copy of this loop that
            // `render_pass` runs after detecting AVX2.
            if unsafe { simd::table8(&self.view, &s.xs, &s.ys, &s.fps, row, i0) } {
                k0 = 8;
            }
        }
        for k in k0..s.n {
            put(
                row,
                i0 + k,
                self.scene.sample_table(s.xs[k], s.ys[k], s.fps[k]),
            );
        }
    }

    /// Deep inside the tea bag, nothing on top: the bag kernel. Returns
    /// whether it did the span.
    #[inline(always)]
    #[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
    fn bag_span<const AVX2: bool>(&self, s: &Span, row: &mut [f32], i0: usize) -> bool {
        #[cfg(target_arch = "x86_64")]
        if AVX2
            && s.n == 8
            && s.all_hit
            && let Some(bv) = &self.bag_view
            && self.scene.nothing_above(&s.area, s.fp_max)
        {
            let mut rgb = [[0.0f32; 3]; 8];
            // SAFETY: AVX2 is true only in the copy of this loop that
            // `render_pass` runs after detecting AVX2.
            if unsafe {
                simd::bag8(
                    &self.view,
                    bv,
                    self.scene.only_bag(&s.area, s.fp_max),
                    false,
                    &s.xs,
                    &s.ys,
                    &s.fps,
                    &mut rgb,
                )
            } {
                for (k, c) in rgb.into_iter().enumerate() {
                    put(row, i0 + k, c);
                }
                return true;
            }
        }
        false
    }

    /// Pixel (i, j) whose centre ray hits the table at (x, y) with
    /// footprint `fp` (NaN: it misses): one sample, or 4 × 4 near an edge.
    #[inline(always)]
    fn pixel<const AVX2: bool>(&self, j: usize, i: usize, x: f32, y: f32, fp: f32) -> [f32; 3] {
        if x.is_nan() {
            return BACKGROUND;
        }
        let (rgb, near) = self.scene.sample(x, y, fp);
        if near >= fp && !self.near_relief_outline(x, y, fp) {
            return rgb;
        }
        // Near an edge: 4 × 4 supersampling with rays interpolated
        // between the pixel's corner rays.
        let (w, corners) = (self.w, self.rays.corners);
        let c00 = corners[j * (w + 1) + i];
        let c10 = corners[j * (w + 1) + i + 1];
        let c01 = corners[(j + 1) * (w + 1) + i];
        let c11 = corners[(j + 1) * (w + 1) + i + 1];
        // The sub-samples' table points (NaN where a ray misses).
        let (mut sx, mut sy) = ([f32::NAN; 16], [f32::NAN; 16]);
        let mut sub_area = Bbox::EMPTY;
        let mut sub_all = true;
        for (q, (b, a)) in SUB
            .iter()
            .flat_map(|b| SUB.iter().map(move |a| (*b, *a)))
            .enumerate()
        {
            let rx = (c00[0] * (1.0 - a) + c10[0] * a) * (1.0 - b)
                + (c01[0] * (1.0 - a) + c11[0] * a) * b;
            let ry = (c00[1] * (1.0 - a) + c10[1] * a) * (1.0 - b)
                + (c01[1] * (1.0 - a) + c11[1] * a) * b;
            match self.hit(rx, ry) {
                Some((x, y, _, _)) => {
                    (sx[q], sy[q]) = (x, y);
                    sub_area = sub_area.union(Bbox {
                        x0: x,
                        y0: y,
                        x1: x,
                        y1: y,
                    });
                }
                None => sub_all = false,
            }
        }
        let fq = fp * 0.25;
        let mut cols = [[0.0f32; 3]; 16];
        if !(sub_all && self.outline_bag::<AVX2>(&sx, &sy, &sub_area, fq, &mut cols)) {
            for (q, c) in cols.iter_mut().enumerate() {
                *c = if sx[q].is_nan() {
                    BACKGROUND
                } else {
                    self.scene.sample_at(sx[q], sy[q], fq).0
                };
            }
        }
        let mut sum = [0.0f32; 3];
        for col in cols {
            sum[0] += col[0];
            sum[1] += col[1];
            sum[2] += col[2];
        }
        scale3(sum, 1.0 / 16.0)
    }

    /// On the tea bag's outline with nothing else near: the sub-samples
    /// through the bag kernel, each lane bag or ring. Returns whether it
    /// filled `cols`.
    #[inline(always)]
    #[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
    fn outline_bag<const AVX2: bool>(
        &self,
        sx: &[f32; 16],
        sy: &[f32; 16],
        sub_area: &Bbox,
        fq: f32,
        cols: &mut [[f32; 3]; 16],
    ) -> bool {
        #[cfg(target_arch = "x86_64")]
        if AVX2
            && let Some(bv) = &self.bag_view
            && self.scene.nothing_above(sub_area, fq)
            && self.scene.only_bag(sub_area, fq)
        {
            let h8 = |a: &[f32; 16], o: usize| -> [f32; 8] { std::array::from_fn(|q| a[o + q]) };
            let mut halves = [[[0.0f32; 3]; 8]; 2];
            let f8 = [fq; 8];
            let done = (0..2).all(|k| {
                // SAFETY: AVX2 is true only in the copy of this loop that
                // `render_pass` runs after detecting AVX2.
                unsafe {
                    simd::bag8(
                        &self.view,
                        bv,
                        true,
                        true,
                        &h8(sx, 8 * k),
                        &h8(sy, 8 * k),
                        &f8,
                        &mut halves[k],
                    )
                }
            });
            if done {
                cols[..8].copy_from_slice(&halves[0]);
                cols[8..].copy_from_slice(&halves[1]);
            }
            return done;
        }
        false
    }
}
