//! The renderer: inverse projection of every pixel onto the table plane.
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

use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};

use super::apriltag::tag36h11_pattern;
use super::camera_model::{CameraModel, Intrinsics};
use super::photo::PhotoBank;
use super::scene::{DistractorShape, Pattern, PhotoRef, SceneParams, TableKind, Target};
use super::texture::{Texture, fbm, fbm_p, hash64, value_noise, value_noise_p};
use super::truth::{self, GroundTruth};
use super::{Distortion, RenderError};

// ---------------------------------------------------------------- geometry

/// World → object-local transform on the table plane.
#[derive(Debug, Clone, Copy)]
struct Local {
    cx: f32,
    cy: f32,
    c: f32,
    s: f32,
}

impl Local {
    fn new(center: [f64; 2], yaw: f64) -> Self {
        Self {
            cx: center[0] as f32,
            cy: center[1] as f32,
            c: yaw.cos() as f32,
            s: yaw.sin() as f32,
        }
    }
    #[inline]
    fn to_local(self, x: f32, y: f32) -> (f32, f32) {
        let (dx, dy) = (x - self.cx, y - self.cy);
        (self.c * dx + self.s * dy, -self.s * dx + self.c * dy)
    }
    fn to_world(self, lx: f32, ly: f32) -> [f32; 2] {
        [
            self.cx + self.c * lx - self.s * ly,
            self.cy + self.s * lx + self.c * ly,
        ]
    }
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Bbox {
    pub(super) x0: f32,
    pub(super) y0: f32,
    pub(super) x1: f32,
    pub(super) y1: f32,
}

impl Bbox {
    /// Holds nothing, and is the identity of [`Bbox::union`].
    const EMPTY: Bbox = Bbox {
        x0: f32::INFINITY,
        y0: f32::INFINITY,
        x1: f32::NEG_INFINITY,
        y1: f32::NEG_INFINITY,
    };
    /// Whether the box spans any x at all ([`Bbox::EMPTY`] does not).
    fn spans(&self) -> bool {
        self.x0 <= self.x1
    }
    fn around(center: [f32; 2], radius: f32) -> Self {
        Self {
            x0: center[0] - radius,
            y0: center[1] - radius,
            x1: center[0] + radius,
            y1: center[1] + radius,
        }
    }
    fn union(self, o: Bbox) -> Bbox {
        Bbox {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
        }
    }
    /// Whether `o` widened by `m` overlaps this box.
    #[inline]
    fn overlaps(&self, o: &Bbox, m: f32) -> bool {
        self.x1 > o.x0 - m && self.x0 < o.x1 + m && self.y1 > o.y0 - m && self.y0 < o.y1 + m
    }
    #[inline]
    fn contains(&self, x: f32, y: f32, m: f32) -> bool {
        x > self.x0 - m && x < self.x1 + m && y > self.y0 - m && y < self.y1 + m
    }
}

#[inline]
fn sd_round_rect(lx: f32, ly: f32, hx: f32, hy: f32, r: f32) -> f32 {
    let qx = lx.abs() - (hx - r);
    let qy = ly.abs() - (hy - r);
    let (ox, oy) = (qx.max(0.0), qy.max(0.0));
    (ox * ox + oy * oy).sqrt() + qx.max(qy).min(0.0) - r
}

#[inline]
fn dist2_segment(px: f32, py: f32, a: [f32; 2], b: [f32; 2]) -> f32 {
    let (bx, by) = (b[0] - a[0], b[1] - a[1]);
    let (qx, qy) = (px - a[0], py - a[1]);
    let t = ((qx * bx + qy * by) / (bx * bx + by * by).max(1e-12)).clamp(0.0, 1.0);
    let (dx, dy) = (qx - t * bx, qy - t * by);
    dx * dx + dy * dy
}

#[inline]
fn dist_segment(px: f32, py: f32, a: [f32; 2], b: [f32; 2]) -> f32 {
    dist2_segment(px, py, a, b).sqrt()
}

/// Soft fall-off (1 + x/4)⁻⁴ ≈ exp(−x) for x ≥ 0 (same shape, slightly
/// longer tail): a libm exp per pixel was measurable in the frame time.
#[inline(always)]
fn soft_exp_neg(x: f32) -> f32 {
    let q = 1.0 + 0.25 * x.max(0.0);
    let q2 = q * q;
    1.0 / (q2 * q2)
}

#[inline]
fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[inline]
fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[inline]
fn scale3(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

// ----------------------------------------------------------------- objects

/// How far (m) the soft contact shadow of a flat object reaches on the table.
pub(super) const AO_REACH: f32 = 0.005;

#[derive(Debug, Clone, Copy)]
enum Shape {
    RoundRect { hx: f32, hy: f32, r: f32 },
    Disc { r: f32 },
    Capsule { h: f32, r: f32 },
}

#[derive(Debug, Clone)]
struct Obj {
    frame: Local,
    shape: Shape,
    bbox: Bbox,
    color: [f32; 3],
    color2: [f32; 3],
    pattern: Pattern,
    seed: u64,
    /// A photo printed over the whole object (replaces `pattern`).
    photo: Option<ObjPhoto>,
}

/// A distractor's photo and its albedo scale.
#[derive(Debug, Clone)]
struct ObjPhoto {
    tex: Arc<Texture>,
    tint: [f32; 3],
}

impl Obj {
    /// Half extents of the shape's bounding rectangle in its own frame
    /// (the rectangle a photo is stretched over).
    fn half_extent(&self) -> [f32; 2] {
        match self.shape {
            Shape::RoundRect { hx, hy, .. } => [hx, hy],
            Shape::Disc { r } => [r, r],
            Shape::Capsule { h, r } => [h + r, r],
        }
    }

    #[inline]
    fn sd(&self, lx: f32, ly: f32) -> f32 {
        match self.shape {
            Shape::RoundRect { hx, hy, r } => sd_round_rect(lx, ly, hx, hy, r),
            Shape::Disc { r } => (lx * lx + ly * ly).sqrt() - r,
            Shape::Capsule { h, r } => {
                let qx = (lx.abs() - h).max(0.0);
                (qx * qx + ly * ly).sqrt() - r
            }
        }
    }

    fn albedo(&self, lx: f32, ly: f32, detail: &Texture) -> [f32; 3] {
        let n = detail.sample_wrap_n::<1>(lx * 4000.0 + 31.0, ly * 4000.0 + 17.0)[0];
        let base = match (&self.photo, self.pattern) {
            (Some(p), _) => {
                let [hx, hy] = self.half_extent();
                let t = p.tex.sample_clamp(
                    (lx / hx * 0.5 + 0.5) * p.tex.w as f32,
                    (0.5 - ly / hy * 0.5) * p.tex.h as f32,
                );
                [t[0] * p.tint[0], t[1] * p.tint[1], t[2] * p.tint[2]]
            }
            (None, Pattern::Solid) => self.color,
            (None, Pattern::Stripes) => {
                let s = (lx / 0.004).rem_euclid(2.0);
                mix(
                    self.color,
                    self.color2,
                    smoothstep(0.9, 1.1, s) - smoothstep(1.9, 2.0, s),
                )
            }
            (None, Pattern::Print) => {
                let row = (ly / 0.0035).floor();
                let fr = ly / 0.0035 - row;
                let word = value_noise(lx / 0.004, row * 3.1, self.seed);
                let ink = (fr > 0.3 && fr < 0.7 && word > 0.45) as u8 as f32;
                mix(self.color, self.color2, ink * 0.85)
            }
        };
        let shade = match self.shape {
            // A pen is a cylinder: darker towards its sides, a highlight on top.
            Shape::Capsule { r, .. } => {
                let t = (ly / r).clamp(-1.0, 1.0);
                let c = (1.0 - t * t).sqrt();
                0.45 + 0.55 * c + 0.35 * (-(t - 0.3) * (t - 0.3) / 0.02).exp()
            }
            Shape::Disc { r } => {
                let d = (lx * lx + ly * ly).sqrt() / r;
                1.0 - 0.15 * smoothstep(0.85, 1.0, d)
            }
            Shape::RoundRect { .. } => 1.0,
        };
        scale3(base, shade * (0.94 + 0.12 * n))
    }
}

#[derive(Debug, Clone)]
struct BagGeom {
    frame: Local,
    hl: f32,
    hw: f32,
    r: f32,
    tex: Texture,
    texel_per_m: f32,
    bbox: Bbox,
    /// Contact-shadow offset in the bag frame (shadow falls away from the light).
    ao_shift: [f32; 2],
    /// The string's segments, lane-parallel for [`Segments::dist2_min`].
    segments: Segments,
    /// Around the string and the tag (and the bag): gates the tag test.
    string_bbox: Bbox,
    /// Around the string's points only: gates the segment distances.
    cord_bbox: Bbox,
    /// Around each segment of the string (its two points' boxes): a point
    /// outside all of them (by more than its footprint) is more than 2 mm
    /// from the string, so the string neither covers it nor puts an edge
    /// within its footprint.
    seg_bboxes: Vec<Bbox>,
    string_color: [f32; 3],
    tag: Option<(Obj, [f32; 3])>,
}

impl BagGeom {
    /// Whether the string can matter anywhere in `area` (footprint `fp`):
    /// some segment's box, widened by `fp`, meets it. Where it does not,
    /// every point is over 2 mm − rounding from the cord, so `albedo`'s
    /// cord test finds neither a hit nor an edge within the footprint.
    #[inline]
    fn near_cord(&self, area: &Bbox, fp: f32) -> bool {
        area.overlaps(&self.cord_bbox, fp) && self.seg_bboxes.iter().any(|s| area.overlaps(s, fp))
    }
}

/// Up to [`Segments::N`] segments of a polyline, one array per quantity
/// so that [`Segments::dist2_min`] runs lane-parallel.
#[derive(Debug, Clone)]
struct Segments {
    /// Start points.
    ax: [f32; Segments::N],
    ay: [f32; Segments::N],
    /// Start-to-end vectors.
    bx: [f32; Segments::N],
    by: [f32; Segments::N],
    /// `(bx² + by²).max(1e-12)`, as `dist2_segment` computes it.
    den: [f32; Segments::N],
}

impl Segments {
    const N: usize = 16;

    /// The segments between consecutive `points`; unused lanes repeat the
    /// last segment (a minimum is unchanged by a repeat). No points: zeros
    /// (never queried: the empty cord box holds no point).
    fn new(points: &[[f32; 2]]) -> Self {
        let segs: Vec<[[f32; 2]; 2]> = points.windows(2).map(|w| [w[0], w[1]]).collect();
        assert!(segs.len() <= Self::N, "string of {} segments", segs.len());
        let seg = |k: usize| segs.get(k.min(segs.len().saturating_sub(1))).copied();
        let lane = |f: &dyn Fn([[f32; 2]; 2]) -> f32| -> [f32; Self::N] {
            std::array::from_fn(|k| seg(k).map_or(0.0, f))
        };
        Self {
            ax: lane(&|s| s[0][0]),
            ay: lane(&|s| s[0][1]),
            bx: lane(&|s| s[1][0] - s[0][0]),
            by: lane(&|s| s[1][1] - s[0][1]),
            den: lane(&|s| {
                let (bx, by) = (s[1][0] - s[0][0], s[1][1] - s[0][1]);
                (bx * bx + by * by).max(1e-12)
            }),
        }
    }

    /// The smallest `dist2_segment` from (px, py) over the segments: the
    /// same operations per segment, and the minimum of non-NaN values
    /// does not depend on the order it is taken in (all are ≥ +0).
    #[inline(always)]
    fn dist2_min(&self, px: f32, py: f32) -> f32 {
        let mut d = [0.0f32; Self::N];
        for (k, d) in d.iter_mut().enumerate() {
            let (bx, by) = (self.bx[k], self.by[k]);
            let (qx, qy) = (px - self.ax[k], py - self.ay[k]);
            let t = ((qx * bx + qy * by) / self.den[k]).clamp(0.0, 1.0);
            let (dx, dy) = (qx - t * bx, qy - t * by);
            *d = dx * dx + dy * dy;
        }
        // Pairwise: lanes stay in vectors.
        let mut n = Self::N;
        while n > 1 {
            n /= 2;
            for k in 0..n {
                d[k] = if d[k + n] < d[k] { d[k + n] } else { d[k] };
            }
        }
        d[0]
    }
}

#[derive(Debug, Clone)]
struct TagsGeom {
    sheet: Local,
    half: [f32; 2],
    bbox: Bbox,
    centers: [[f32; 2]; 4],
    patterns: [[[bool; 10]; 10]; 4],
    cell: f32,
    paper: [f32; 3],
}

#[derive(Debug, Clone)]
enum TargetGeom {
    Bag(Box<BagGeom>),
    Tags(Box<TagsGeom>),
}

#[derive(Debug, Clone, Copy)]
pub(super) struct ShadowGeom {
    pub(super) a: [f32; 2],
    pub(super) b: [f32; 2],
    pub(super) half_width: f32,
    pub(super) penumbra: f32,
    pub(super) strength: f32,
    pub(super) bbox: Bbox,
}

/// What the table-only path reads from a [`Scene`] (for the SIMD kernel).
#[derive(Debug, Clone, Copy)]
pub(super) struct TableView<'a> {
    pub(super) table: &'a [Texture],
    pub(super) detail: &'a Texture,
    /// `detail`'s first channel, one byte a texel in the same layout, plus
    /// 3 bytes of padding (for 4-byte gathers at byte offsets).
    pub(super) detail_r: &'a [u8],
    pub(super) shadow: Option<&'a ShadowGeom>,
    /// The scene's table and lighting constants as eight-lane splats.
    pub(super) splat: TableSplat,
    /// [`Scene::shapes_bbox`]: a point outside it, widened by its own
    /// footprint plus [`AO_REACH`], sees only the table.
    pub(super) shapes_bbox: Bbox,
    /// [`Scene::shape_boxes`] and the tea bag's box: so does a point
    /// outside each of these, widened the same way.
    pub(super) shape_boxes: &'a [Bbox],
    pub(super) bag_bbox: Option<Bbox>,
}

/// A [`TableView`]'s per-frame constants, each repeated in eight lanes,
/// made once per pass: the SIMD kernels read them as memory operands
/// instead of broadcasting them again for every group of eight pixels.
/// The values are exactly the scalars the kernels broadcast before.
#[derive(Debug, Clone, Copy)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(super) struct TableSplat {
    /// `texel_per_m / 2^level` per mip level.
    pub(super) ks: [[f32; 8]; 3],
    /// Per mip level: texture width − 1, height − 1 and width / 4.
    pub(super) table_m: [[[i32; 8]; 3]; 3],
    /// The same for `detail`.
    pub(super) detail_m: [[i32; 8]; 3],
    pub(super) texel_per_m: [f32; 8],
    /// cos, sin and −sin of the grain angle.
    pub(super) rot: [[f32; 8]; 3],
    pub(super) origin: [[f32; 8]; 2],
    pub(super) detail_gain: [f32; 8],
    pub(super) ambient: [f32; 8],
    pub(super) directional: [f32; 8],
    pub(super) hotspot: [[f32; 8]; 2],
    pub(super) hotspot_inv_r2: [f32; 8],
    pub(super) hotspot_gain: [f32; 8],
    pub(super) gain: [[f32; 8]; 3],
}

/// Width − 1, height − 1 and width / 4 of `t`, splatted.
fn tex_masks(t: &Texture) -> [[i32; 8]; 3] {
    [
        [(t.w - 1) as i32; 8],
        [(t.h - 1) as i32; 8],
        [(t.w >> 2) as i32; 8],
    ]
}

/// A scene compiled for rendering: textures generated, shapes prepared.
/// Build once per scene (milliseconds), render many frames from it.
#[derive(Debug, Clone)]
pub struct Scene {
    params: SceneParams,
    /// Mip levels of the table texture (full, 1/2, 1/4 resolution).
    table: Vec<Texture>,
    table_texel_per_m: f32,
    table_origin: [f32; 2],
    /// cos, sin of the grain angle.
    table_rot: [f32; 2],
    detail: Texture,
    /// See [`TableView::detail_r`].
    detail_r: Vec<u8>,
    detail_gain: f32,
    target: TargetGeom,
    above: Vec<Obj>,
    below: Vec<Obj>,
    /// Union of every box [`Scene::only_table`] tests (shapes above and
    /// below, the target's, its tag's and its cord's): an area that misses
    /// it, widened by the larger margin, misses each of them.
    shapes_bbox: Bbox,
    /// The boxes whose union is `shapes_bbox`, one by one, bar the tea
    /// bag's (`bag_bbox`).
    shape_boxes: Vec<Bbox>,
    bag_bbox: Option<Bbox>,
    shadow: Option<ShadowGeom>,
    ambient: f32,
    directional: f32,
    hotspot: [f32; 2],
    hotspot_inv_r2: f32,
    hotspot_gain: f32,
    gain: [f32; 3],
}

fn white_balance(k: f32) -> [f32; 3] {
    // Light colour by temperature, relative to the camera's fixed 5500 K
    // white point; half the tint survives (the camera's auto white balance
    // removes the rest), luminance kept.
    const T: [(f32, [f32; 3]); 6] = [
        (2700.0, [1.0, 0.66, 0.34]),
        (3500.0, [1.0, 0.76, 0.52]),
        (4500.0, [1.0, 0.87, 0.73]),
        (5500.0, [1.0, 0.94, 0.86]),
        (6500.0, [1.0, 0.98, 0.98]),
        (7500.0, [0.93, 0.95, 1.0]),
    ];
    let k = k.clamp(2700.0, 7500.0);
    let i = T.iter().position(|e| e.0 >= k).unwrap_or(5).max(1);
    let (k0, c0) = T[i - 1];
    let (k1, c1) = T[i];
    let c = mix(c0, c1, (k - k0) / (k1 - k0));
    let w = T[3].1;
    let ratio = [c[0] / w[0], c[1] / w[1], c[2] / w[2]];
    let tint = ratio.map(|r| 1.0 + (r - 1.0) * 0.5);
    let lum = 0.3 * tint[0] + 0.59 * tint[1] + 0.11 * tint[2];
    tint.map(|t| t / lum)
}

fn table_texture(p: &SceneParams) -> (Texture, f32) {
    // A power of two (wrapping by mask): 0.78 mm texels over a 0.4 m tile.
    // Every pattern is periodic over the tile (integer cell counts), so the
    // texture repeats without a seam; the grain angle is applied at lookup.
    const N: usize = 512;
    const TILE: f32 = 0.40;
    let t = &p.table;
    let k = N as f32 / TILE;
    let cells = |scale: f64| ((f64::from(TILE) / scale.max(1e-4)).round() as i32).max(1);
    let n = cells(t.feature_scale);
    let seed = hash64(p.seed ^ 0x7AB1E);
    let (a, b) = (t.color_a, t.color_b);
    let tau = std::f32::consts::TAU;
    let tex = Texture::generate(N, N, |tx, ty| {
        // Tile coordinates in [0, 1); grain runs along X.
        let (x, y) = (tx / N as f32, ty / N as f32);
        let low = fbm_p(x, y, 5, 5, 3, seed ^ 1);
        let rgb = match t.kind {
            TableKind::Wood => {
                // Growth rings: long, gently wandering lines along the grain,
                // with fine dark pore streaks.
                let warp = fbm_p(x, y, 1, 6, 3, seed ^ 2);
                let g = y * n as f32 + 1.5 * warp + 0.3 * (x * tau).sin();
                let ring = (0.5 + 0.5 * (g * tau).sin()).powi(4);
                let pores = value_noise_p(x * 40.0, y * 900.0, seed ^ 3, 40, 900);
                let streak = smoothstep(0.6, 0.95, pores);
                let base = mix(a, b, (0.55 * ring + 0.5 * streak).min(1.0));
                scale3(base, 0.88 + 0.24 * low)
            }
            TableKind::Laminate => {
                let sp = value_noise_p(x * n as f32, y * n as f32, seed ^ 4, n, n);
                let n2 = (n as f32 / 0.6) as i32;
                let sp2 = value_noise_p(x * n2 as f32, y * n2 as f32, seed ^ 5, n2, n2);
                let m = smoothstep(0.74, 0.86, sp) * 0.45 + smoothstep(0.8, 0.9, sp2) * 0.3;
                scale3(mix(a, b, m.min(1.0)), 0.95 + 0.1 * low)
            }
            TableKind::Cloth => {
                let (fu, fv) = (x * n as f32, y * n as f32);
                let (iu, iv) = (fu.floor(), fv.floor());
                let over = ((iu + iv) as i64).rem_euclid(2) == 0;
                let (tu, tv) = (fu - iu, fv - iv);
                let prof = if over {
                    (tv * std::f32::consts::PI).sin()
                } else {
                    (tu * std::f32::consts::PI).sin()
                };
                let thread = if over {
                    value_noise_p(iu, 0.5, seed ^ 6, n, 1)
                } else {
                    value_noise_p(iv, 0.5, seed ^ 8, n, 1)
                };
                let col = mix(a, b, if over { 0.25 } else { 0.6 } + 0.2 * thread);
                scale3(col, (0.55 + 0.45 * prof.sqrt()) * (0.9 + 0.2 * low))
            }
            TableKind::Plain => {
                let blot = fbm_p(x, y, n, n, 4, seed ^ 7);
                scale3(mix(a, b, blot), 0.93 + 0.14 * low)
            }
        };
        [rgb[0], rgb[1], rgb[2], 0.0]
    });
    (tex, k)
}

fn detail_texture(seed: u64) -> Texture {
    // Fine grain at 0.125 mm: keeps close-up, high-resolution views from
    // looking like a blurred photo of a texture.
    Texture::generate(128, 128, |x, y| {
        let n = 0.6 * value_noise(x * 0.5, y * 0.5, seed) + 0.4 * value_noise(x, y, seed ^ 9);
        [n, 0.0, 0.0, 0.0]
    })
}

fn bag_texture(p: &super::scene::BagParams, seed: u64) -> (Texture, f32) {
    const K: f32 = 4000.0; // texels per metre: 0.25 mm
    let (hl, hw) = (p.length as f32 / 2.0, p.width as f32 / 2.0);
    let (w, h) = (
        ((2.0 * hl) * K).ceil() as usize,
        ((2.0 * hw) * K).ceil() as usize,
    );
    let seal = p.seal_width as f32;
    let (paper, tea) = (p.paper, p.tea);
    let mut rng = hash64(seed ^ 0xBA6);
    let mut next = || {
        rng = hash64(rng);
        (rng >> 40) as f32 / (1u64 << 24) as f32
    };
    let a1 = next() * std::f32::consts::PI;
    let a2 = a1 + 1.0 + next();
    let label = p.label.map(|ink| {
        let lw = (hl - seal) * (0.5 + 0.3 * next());
        let lh = (hw - seal) * (0.35 + 0.3 * next());
        let cx = (next() - 0.5) * (2.0 * (hl - seal) - 2.0 * lw).max(0.0);
        let cy = (next() - 0.5) * (2.0 * (hw - seal) - 2.0 * lh).max(0.0);
        (ink, [cx, cy], [lw, lh])
    });
    let tex = Texture::generate(w, h, |tx, ty| {
        let mx = tx / K - hl;
        let my = hw - ty / K;
        let e = (hl - mx.abs()).min(hw - my.abs());
        // Fibres: two families of stretched noise at different angles.
        let (c1, s1) = (a1.cos(), a1.sin());
        let (c2, s2) = (a2.cos(), a2.sin());
        let f1 = value_noise(
            (c1 * mx + s1 * my) * 900.0,
            (-s1 * mx + c1 * my) * 9000.0,
            seed ^ 11,
        );
        let f2 = value_noise(
            (c2 * mx + s2 * my) * 700.0,
            (-s2 * mx + c2 * my) * 7000.0,
            seed ^ 12,
        );
        let cloud = fbm(mx * 250.0, my * 250.0, 3, seed ^ 13);
        let mut col = scale3(paper, 0.9 + 0.07 * f1 + 0.05 * f2 + 0.06 * cloud);
        let trans;
        if e < seal {
            // Crimped seal: fine ridges across the border, single thin layer.
            let along = if hl - mx.abs() < hw - my.abs() {
                my
            } else {
                mx
            };
            let ridge = 0.5 + 0.5 * (along * std::f32::consts::TAU / 0.0009).sin();
            col = scale3(col, 0.93 + 0.08 * ridge);
            trans = 0.14;
        } else {
            let inner = e - seal;
            // Tea leaves showing through: mottled and granular.
            // Tea leaves showing through: clumps (low frequency) made of
            // granules (high frequency), densest towards the middle where
            // the leaves settle.
            let m = fbm(mx * 180.0, my * 180.0, 4, seed ^ 14);
            let g = value_noise(mx * 2600.0, my * 2600.0, seed ^ 15);
            let g2 = value_noise(mx * 1100.0, my * 1100.0, seed ^ 17);
            let fill = smoothstep(0.0, 0.006, inner);
            let dens = p.tea_amount * fill * (0.55 + 0.45 * smoothstep(0.25, 0.7, m));
            let grain = smoothstep(0.35, 0.8, 0.5 * g + 0.5 * g2);
            let vis = (dens * (0.45 + 0.75 * grain)).min(0.9);
            let leaf = mix(tea, scale3(tea, 0.55), g2);
            col = mix(col, leaf, vis);
            // Pillow: brighter in the middle, a groove along the seal line.
            let (nx, ny) = (mx / hl, my / hw);
            let bulge = 0.93 + 0.1 * (1.0 - (nx * nx * nx * nx + ny * ny * ny * ny).min(1.0));
            let groove = 1.0 - 0.12 * (-(inner / 0.0008) * (inner / 0.0008)).exp();
            col = scale3(col, bulge * groove);
            if let Some((ink, c, hsz)) = label {
                let d = sd_round_rect(mx - c[0], my - c[1], hsz[0], hsz[1], 0.001);
                if d < 0.0 {
                    let row = ((my - c[1]) / 0.0025).floor();
                    let fr = (my - c[1]) / 0.0025 - row;
                    let word = value_noise((mx - c[0]) / 0.003, row * 2.7, seed ^ 16);
                    let text = (fr > 0.35 && fr < 0.75 && word > 0.5 && d < -0.002) as u8 as f32;
                    let inked = mix(ink, paper, text * 0.8);
                    col = mix(
                        col,
                        [
                            col[0] * inked[0] * 1.2,
                            col[1] * inked[1] * 1.2,
                            col[2] * inked[2] * 1.2,
                        ],
                        0.85,
                    );
                }
            }
            trans = 0.04;
        }
        [col[0], col[1], col[2], trans]
    });
    (tex, K)
}

impl Scene {
    /// Compile `params` (generates textures). A scene that names photos
    /// needs [`Scene::with_photos`].
    pub fn new(params: &SceneParams) -> Result<Self, RenderError> {
        Self::with_photos(params, None)
    }

    /// Compile `params`, taking the photos it names from `photos`.
    pub fn with_photos(
        params: &SceneParams,
        photos: Option<&PhotoBank>,
    ) -> Result<Self, RenderError> {
        let bad = |field: &'static str, value: f64| RenderError::InvalidScene { field, value };
        let photo = |field: String, r: &PhotoRef| -> Result<Arc<Texture>, RenderError> {
            photos
                .and_then(|b| b.get(&r.name))
                .cloned()
                .ok_or_else(|| RenderError::MissingPhoto {
                    field,
                    name: r.name.clone(),
                    hint: if photos.is_none() {
                        " (no photo bank given)"
                    } else {
                        ""
                    },
                })
        };
        let (table0, table_texel_per_m) = match &params.table.photo {
            None => table_texture(params),
            Some(r) => {
                if !(r.size_m > 0.01 && r.size_m < 100.0) {
                    return Err(bad("table.photo.size_m", r.size_m));
                }
                let t = photo("table.photo".into(), r)?;
                (
                    super::photo::table_texture(&t, r.tint),
                    t.w as f32 / r.size_m as f32,
                )
            }
        };
        let table1 = table0.half();
        let table2 = table1.half();
        let table = vec![table0, table1, table2];
        let seed = params.seed;
        let target = match &params.target {
            Target::TeaBag(b) => {
                for (f, v) in [("bag.length", b.length), ("bag.width", b.width)] {
                    if !(v > 0.005 && v < 1.0) {
                        return Err(bad(f, v));
                    }
                }
                if !(b.corner_radius >= 0.0 && b.corner_radius < b.width.min(b.length) / 2.0) {
                    return Err(bad("bag.corner_radius", b.corner_radius));
                }
                let frame = Local::new(b.center, b.yaw);
                let (hl, hw) = (b.length as f32 / 2.0, b.width as f32 / 2.0);
                let (tex, texel_per_m) = bag_texture(b, seed);
                let center = [b.center[0] as f32, b.center[1] as f32];
                let bbox = Bbox::around(center, (hl * hl + hw * hw).sqrt() + 0.004);
                let az = params.lighting.azimuth as f32 - b.yaw as f32;
                let ao_shift = [-az.cos() * 0.0015, -az.sin() * 0.0015];
                let (mut string, mut string_bbox, mut tag) = (Vec::new(), bbox, None);
                let mut cord_bbox: Option<Bbox> = None;
                if let Some(t) = &b.tag {
                    let start = [hl - 0.003, 0.0];
                    let end = [
                        t.offset[0] as f32 - (t.size[1] as f32 / 2.0) * (t.yaw as f32).cos(),
                        t.offset[1] as f32 - (t.size[1] as f32 / 2.0) * (t.yaw as f32).sin(),
                    ];
                    let bow = t.string_bow as f32;
                    for k in 0..=12 {
                        let s = k as f32 / 12.0;
                        let lx = start[0] + (end[0] - start[0]) * s;
                        let ly = start[1]
                            + (end[1] - start[1]) * s
                            + bow * (s * std::f32::consts::PI).sin();
                        string.push(frame.to_world(lx, ly));
                    }
                    for p in &string {
                        let pb = Bbox::around(*p, 0.002);
                        string_bbox = string_bbox.union(pb);
                        cord_bbox = Some(cord_bbox.map_or(pb, |c| c.union(pb)));
                    }
                    let tc = frame.to_world(t.offset[0] as f32, t.offset[1] as f32);
                    let tyaw = b.yaw + t.yaw;
                    let (hx, hy) = (t.size[1] as f32 / 2.0, t.size[0] as f32 / 2.0);
                    let obj = Obj {
                        frame: Local::new([f64::from(tc[0]), f64::from(tc[1])], tyaw),
                        shape: Shape::RoundRect { hx, hy, r: 0.0008 },
                        bbox: Bbox::around(tc, (hx * hx + hy * hy).sqrt() + 0.001),
                        color: t.color,
                        color2: t.ink,
                        pattern: Pattern::Print,
                        seed: seed ^ 0x7A6,
                        photo: None,
                    };
                    string_bbox = string_bbox.union(obj.bbox);
                    tag = Some((obj, t.ink));
                }
                let seg_bboxes = string
                    .windows(2)
                    .map(|w| Bbox::around(w[0], 0.002).union(Bbox::around(w[1], 0.002)))
                    .collect();
                TargetGeom::Bag(Box::new(BagGeom {
                    frame,
                    hl,
                    hw,
                    r: b.corner_radius as f32,
                    tex,
                    texel_per_m,
                    bbox,
                    ao_shift,
                    segments: Segments::new(&string),
                    string_bbox,
                    seg_bboxes,
                    // No string: an empty box (nothing is inside it).
                    cord_bbox: cord_bbox.unwrap_or(Bbox::EMPTY),
                    string_color: scale3(b.paper, 0.95),
                    tag,
                }))
            }
            Target::AprilTags(t) => {
                if !(t.tag_size > 0.005 && t.spacing > t.tag_size * 1.25) {
                    return Err(bad("apriltags.spacing", t.spacing));
                }
                let mut patterns = [[[false; 10]; 10]; 4];
                for (k, id) in t.ids.iter().enumerate() {
                    patterns[k] =
                        tag36h11_pattern(*id).ok_or(bad("apriltags.ids", f64::from(*id)))?;
                }
                let h = (t.spacing / 2.0) as f32;
                let cell = t.tag_size as f32 / 8.0;
                let half = [h + 7.0 * cell, h + 7.0 * cell];
                let sheet = Local::new(t.center, t.yaw);
                let center = [t.center[0] as f32, t.center[1] as f32];
                TargetGeom::Tags(Box::new(TagsGeom {
                    sheet,
                    half,
                    bbox: Bbox::around(center, half[0] * std::f32::consts::SQRT_2 + 0.002),
                    centers: [[-h, -h], [h, -h], [h, h], [-h, h]],
                    patterns,
                    cell,
                    paper: [0.82, 0.82, 0.8],
                }))
            }
        };
        let mut above = Vec::new();
        let mut below = Vec::new();
        for (i, d) in params.distractors.iter().enumerate() {
            let (shape, radius) = match d.shape {
                DistractorShape::Rect { half, radius } => (
                    Shape::RoundRect {
                        hx: half[0] as f32,
                        hy: half[1] as f32,
                        r: (radius as f32).min(half[0].min(half[1]) as f32),
                    },
                    half[0].hypot(half[1]) as f32,
                ),
                DistractorShape::Disc { radius } => {
                    (Shape::Disc { r: radius as f32 }, radius as f32)
                }
                DistractorShape::Pen {
                    half_length,
                    radius,
                } => (
                    Shape::Capsule {
                        h: half_length as f32,
                        r: radius as f32,
                    },
                    (half_length + radius) as f32,
                ),
            };
            let photo = match &d.photo {
                None => None,
                Some(r) => Some(ObjPhoto {
                    tex: photo(format!("distractors[{i}].photo"), r)?,
                    tint: r.tint,
                }),
            };
            let obj = Obj {
                frame: Local::new(d.center, d.yaw),
                shape,
                bbox: Bbox::around([d.center[0] as f32, d.center[1] as f32], radius + 0.001),
                color: d.color,
                color2: d.color2,
                pattern: d.pattern,
                seed: hash64(seed ^ i as u64),
                photo,
            };
            if d.above_target {
                above.push(obj)
            } else {
                below.push(obj)
            }
        }
        let shadow = params.shadow.as_ref().map(|s| {
            let a = [s.a[0] as f32, s.a[1] as f32];
            let b = [s.b[0] as f32, s.b[1] as f32];
            let r = (s.half_width + s.penumbra) as f32;
            ShadowGeom {
                a,
                b,
                half_width: s.half_width as f32,
                penumbra: s.penumbra.max(1e-4) as f32,
                strength: s.strength.clamp(0.0, 1.0),
                bbox: Bbox::around(a, r).union(Bbox::around(b, r)),
            }
        });
        let l = &params.lighting;
        let wb = white_balance(l.color_temp_k);
        let gain = wb.map(|w| w * l.exposure.max(0.0));
        let detail = detail_texture(hash64(seed ^ 0xDE7A));
        let detail_r = detail.data.iter().map(|t| t[0]).chain([0; 3]).collect();
        // Every box `Scene::albedo` tests, bar the string's (within it only
        // the tag's and the cord's matter) and the tea bag's.
        let mut shape_boxes: Vec<Bbox> = above.iter().chain(&below).map(|o| o.bbox).collect();
        let mut bag_bbox = None;
        match &target {
            TargetGeom::Bag(b) => {
                bag_bbox = Some(b.bbox);
                if b.cord_bbox.spans() {
                    shape_boxes.push(b.cord_bbox);
                }
                if let Some((t, _)) = &b.tag {
                    shape_boxes.push(t.bbox);
                }
            }
            TargetGeom::Tags(t) => shape_boxes.push(t.bbox),
        }
        let shapes_bbox = shape_boxes
            .iter()
            .chain(&bag_bbox)
            .fold(Bbox::EMPTY, |u, b| u.union(*b));
        Ok(Self {
            params: params.clone(),
            table,
            table_texel_per_m,
            table_origin: match &params.target {
                Target::TeaBag(b) => [b.center[0] as f32 + 0.2, b.center[1] as f32 + 0.2],
                Target::AprilTags(t) => [t.center[0] as f32 + 0.2, t.center[1] as f32 + 0.2],
            },
            table_rot: [
                params.table.angle.cos() as f32,
                params.table.angle.sin() as f32,
            ],
            detail,
            detail_r,
            detail_gain: 0.05 + 0.15 * params.table.roughness,
            target,
            above,
            below,
            shapes_bbox,
            shape_boxes,
            bag_bbox,
            shadow,
            ambient: l.ambient.max(0.0),
            directional: l.directional.max(0.0),
            hotspot: [l.hotspot[0] as f32, l.hotspot[1] as f32],
            hotspot_inv_r2: 1.0 / (l.hotspot_radius.max(1e-3) as f32).powi(2),
            hotspot_gain: l.hotspot_gain.max(0.0),
            gain,
        })
    }

    /// The parameters this scene was built from.
    pub fn params(&self) -> &SceneParams {
        &self.params
    }

    /// Table albedo; `fp` is the pixel footprint (m) and picks the mip
    /// level (no texture shimmer in distant views, and less memory traffic).
    #[inline(always)]
    fn table_albedo(&self, x: f32, y: f32, fp: f32) -> [f32; 3] {
        let k = self.table_texel_per_m;
        let texels = fp * k;
        let level = if texels < 1.5 || fp == 0.0 {
            0
        } else if texels < 3.0 {
            1
        } else {
            2
        };
        let ks = k / (1 << level) as f32;
        let [c, s] = self.table_rot;
        let (u, v) = (c * x + s * y, -s * x + c * y);
        let t = self.table[level].sample_wrap_n::<3>(
            (u + self.table_origin[0]) * ks,
            (v + self.table_origin[1]) * ks,
        );
        // Fine grain only where a pixel is small enough to see it.
        if fp < 0.0006 {
            let d = self.detail.sample_wrap_n::<1>(x * 8000.0, y * 8000.0)[0];
            scale3([t[0], t[1], t[2]], 1.0 + self.detail_gain * (d - 0.5))
        } else {
            [t[0], t[1], t[2]]
        }
    }

    /// Irradiance × camera gain at a table point.
    #[inline(always)]
    fn light(&self, x: f32, y: f32) -> [f32; 3] {
        let mut dir = self.directional;
        if let Some(s) = &self.shadow
            && s.bbox.contains(x, y, 0.0)
        {
            let sd = dist_segment(x, y, s.a, s.b) - s.half_width;
            dir *= 1.0 - s.strength * smoothstep(s.penumbra, -s.penumbra, sd);
        }
        let (dx, dy) = (x - self.hotspot[0], y - self.hotspot[1]);
        // Lamp fall-off 1 / (1 + d²/r²)²: close to a point light's, no exp().
        let q = 1.0 + (dx * dx + dy * dy) * self.hotspot_inv_r2;
        let hot = 1.0 + self.hotspot_gain / (q * q);
        let e = (self.ambient + dir) * hot;
        [self.gain[0] * e, self.gain[1] * e, self.gain[2] * e]
    }

    /// Linear colour at table point (x, y) and the distance to the nearest
    /// shape boundary there (for the anti-aliasing decision).
    /// Like `sample` but with shape bounding boxes tested exactly (`fp`
    /// only chooses texture detail): used for the sub-samples.
    #[inline(always)]
    fn sample_at(&self, x: f32, y: f32, fp: f32) -> ([f32; 3], f32) {
        self.sample(x, y, fp)
    }

    #[inline(always)]
    fn sample(&self, x: f32, y: f32, fp: f32) -> ([f32; 3], f32) {
        let (alb, near) = self.albedo(x, y, fp);
        let l = self.light(x, y);
        ([alb[0] * l[0], alb[1] * l[1], alb[2] * l[2]], near)
    }

    #[inline(always)]
    fn albedo(&self, x: f32, y: f32, fp: f32) -> ([f32; 3], f32) {
        let mut near = f32::INFINITY;
        for o in &self.above {
            if o.bbox.contains(x, y, fp) {
                let (lx, ly) = o.frame.to_local(x, y);
                let sd = o.sd(lx, ly);
                near = near.min(sd.abs());
                if sd < 0.0 {
                    return (o.albedo(lx, ly, &self.detail), near);
                }
            }
        }
        let mut ao = 1.0;
        match &self.target {
            TargetGeom::Bag(b) => {
                if b.bbox.contains(x, y, fp) {
                    let (lx, ly) = b.frame.to_local(x, y);
                    let sd = sd_round_rect(lx, ly, b.hl, b.hw, b.r);
                    near = near.min(sd.abs());
                    if sd < 0.0 {
                        let t = b
                            .tex
                            .sample_clamp((lx + b.hl) * b.texel_per_m, (b.hw - ly) * b.texel_per_m);
                        let tab = self.table_albedo(x, y, fp);
                        let tr = t[3];
                        let col = [
                            t[0] * (1.0 - tr) + tab[0] * tr,
                            t[1] * (1.0 - tr) + tab[1] * tr,
                            t[2] * (1.0 - tr) + tab[2] * tr,
                        ];
                        return (col, near);
                    }
                    // Contact shadow of the bag's thickness on the table.
                    let sds =
                        sd_round_rect(lx - b.ao_shift[0], ly - b.ao_shift[1], b.hl, b.hw, b.r);
                    ao = 1.0
                        - 0.45
                            * soft_exp_neg(sds.max(0.0) / 0.0012)
                            * (0.5 + 0.5 * smoothstep(0.0, 0.0006, sd));
                }
                if b.string_bbox.contains(x, y, fp) {
                    if let Some((tag, _)) = &b.tag
                        && tag.bbox.contains(x, y, fp)
                    {
                        let (lx, ly) = tag.frame.to_local(x, y);
                        let sd = tag.sd(lx, ly);
                        near = near.min(sd.abs());
                        if sd < 0.0 {
                            let mut c = tag.albedo(lx, ly, &self.detail);
                            if let Shape::RoundRect { hx, .. } = tag.shape {
                                // A printed band across the far end of the tag.
                                if lx > hx * 0.25 {
                                    c = mix(c, scale3(tag.color2, 0.9), 0.9);
                                }
                            }
                            return (c, near);
                        }
                    }
                    // Beyond the cord's box by more than fp the string is
                    // farther than fp: neither hit nor near an edge.
                    if b.cord_bbox.contains(x, y, fp) {
                        let d2 = b.segments.dist2_min(x, y);
                        let sd = d2.sqrt() - 0.0003;
                        near = near.min(sd.abs());
                        if sd < 0.0 {
                            return (b.string_color, near);
                        }
                    }
                }
            }
            TargetGeom::Tags(t) => {
                if t.bbox.contains(x, y, fp) {
                    let (lx, ly) = t.sheet.to_local(x, y);
                    let sd = sd_round_rect(lx, ly, t.half[0], t.half[1], 0.0005);
                    near = near.min(sd.abs());
                    if sd < 0.0 {
                        let mut white = true;
                        let h5 = 5.0 * t.cell;
                        for (k, c) in t.centers.iter().enumerate() {
                            let (dx, dy) = (lx - c[0], ly - c[1]);
                            if dx.abs() < h5 + fp && dy.abs() < h5 + fp {
                                // Inside (or next to) a tag: cell edges need anti-aliasing.
                                near = 0.0;
                                if dx.abs() < h5 && dy.abs() < h5 {
                                    let col = ((dx + h5) / t.cell) as usize;
                                    let row = ((h5 - dy) / t.cell) as usize;
                                    white = t.patterns[k][row.min(9)][col.min(9)];
                                }
                            }
                        }
                        let n = self.detail.sample_wrap_n::<1>(x * 6000.0, y * 6000.0)[0];
                        let paper = scale3(t.paper, 0.97 + 0.06 * n);
                        return (if white { paper } else { scale3(paper, 0.06) }, near);
                    }
                }
            }
        }
        for o in &self.below {
            // The box is widened by the contact-shadow reach.
            if o.bbox.contains(x, y, fp + AO_REACH) {
                let (lx, ly) = o.frame.to_local(x, y);
                let sd = o.sd(lx, ly);
                near = near.min(sd.abs());
                if sd < 0.0 {
                    return (scale3(o.albedo(lx, ly, &self.detail), ao), near);
                }
                ao *= 1.0 - 0.4 * soft_exp_neg(sd / 0.0015);
            }
        }
        (scale3(self.table_albedo(x, y, fp), ao), near)
    }

    /// Whether every point of `area` sees only the table: no shape's box,
    /// widened by the footprint `fp` (and the contact-shadow reach), meets
    /// it. There [`Scene::sample`] is exactly the table's colour with no
    /// edge nearby, so a whole span of pixels can skip the shape tests.
    fn only_table(&self, area: &Bbox, fp: f32) -> bool {
        // Far from every shape: one test. Float subtraction rounds
        // monotonically, so missing the union widened by the largest
        // margin (fp + AO_REACH ≥ fp) implies missing each box below
        // (the cord's segment boxes lie within its `cord_bbox`, which
        // `near_cord` tests first).
        if !area.overlaps(&self.shapes_bbox, fp + AO_REACH) {
            return true;
        }
        if self.above.iter().any(|o| area.overlaps(&o.bbox, fp)) {
            return false;
        }
        let target = match &self.target {
            // Within the string's box only the tag and the cord matter
            // (`albedo`), so their own boxes decide.
            TargetGeom::Bag(b) => {
                area.overlaps(&b.bbox, fp)
                    || b.tag
                        .as_ref()
                        .is_some_and(|(t, _)| area.overlaps(&t.bbox, fp))
                    || b.near_cord(area, fp)
            }
            TargetGeom::Tags(t) => area.overlaps(&t.bbox, fp),
        };
        !target
            && !self
                .below
                .iter()
                .any(|o| area.overlaps(&o.bbox, fp + AO_REACH))
    }

    /// The table and lighting, for the SIMD table-only kernel.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(super) fn table_view(&self) -> TableView<'_> {
        TableView {
            table: &self.table,
            detail: &self.detail,
            detail_r: &self.detail_r,
            shadow: self.shadow.as_ref(),
            shapes_bbox: self.shapes_bbox,
            shape_boxes: &self.shape_boxes,
            bag_bbox: self.bag_bbox,
            splat: TableSplat {
                ks: std::array::from_fn(|level| [self.table_texel_per_m / (1 << level) as f32; 8]),
                table_m: std::array::from_fn(|level| tex_masks(&self.table[level])),
                detail_m: tex_masks(&self.detail),
                texel_per_m: [self.table_texel_per_m; 8],
                rot: [
                    [self.table_rot[0]; 8],
                    [self.table_rot[1]; 8],
                    [-self.table_rot[1]; 8],
                ],
                origin: self.table_origin.map(|v| [v; 8]),
                detail_gain: [self.detail_gain; 8],
                ambient: [self.ambient; 8],
                directional: [self.directional; 8],
                hotspot: self.hotspot.map(|v| [v; 8]),
                hotspot_inv_r2: [self.hotspot_inv_r2; 8],
                hotspot_gain: [self.hotspot_gain; 8],
                gain: self.gain.map(|v| [v; 8]),
            },
        }
    }

    /// The tea bag for the SIMD bag-interior kernel, if the target is one.
    #[cfg(target_arch = "x86_64")]
    fn bag_view(&self) -> Option<super::simd::BagView<'_>> {
        match &self.target {
            TargetGeom::Bag(b) => Some(super::simd::BagView {
                frame: [b.frame.cx, b.frame.cy, b.frame.c, b.frame.s],
                hl: b.hl,
                hw: b.hw,
                r: b.r,
                tex: &b.tex,
                texel_per_m: b.texel_per_m,
                ao_shift: b.ao_shift,
                bbox: [b.bbox.x0, b.bbox.y0, b.bbox.x1, b.bbox.y1],
            }),
            TargetGeom::Tags(_) => None,
        }
    }

    /// Whether, around the tea bag, only the bag itself and its contact
    /// shadow can matter in `area`: no string, tag or distractor under the
    /// target within reach.
    #[cfg(target_arch = "x86_64")]
    fn only_bag(&self, area: &Bbox, fp: f32) -> bool {
        let TargetGeom::Bag(b) = &self.target else {
            return false;
        };
        let tag = b
            .tag
            .as_ref()
            .is_some_and(|(t, _)| area.overlaps(&t.bbox, fp));
        !tag && !b.near_cord(area, fp)
            && !self
                .below
                .iter()
                .any(|o| area.overlaps(&o.bbox, fp + AO_REACH))
    }

    /// Whether no shape lying above the target comes within `fp` of `area`.
    #[cfg(target_arch = "x86_64")]
    fn nothing_above(&self, area: &Bbox, fp: f32) -> bool {
        !self.above.iter().any(|o| area.overlaps(&o.bbox, fp))
    }

    /// [`Scene::sample`] where [`Scene::only_table`] holds.
    #[inline(always)]
    fn sample_table(&self, x: f32, y: f32, fp: f32) -> [f32; 3] {
        let alb = self.table_albedo(x, y, fp);
        let l = self.light(x, y);
        [alb[0] * l[0], alb[1] * l[1], alb[2] * l[2]]
    }

    /// The four ground-truth points in the world with their tag ids.
    fn truth_points(&self) -> ([[f64; 3]; 4], Option<[u32; 4]>) {
        match &self.params.target {
            Target::TeaBag(b) => (b.corners_world(), None),
            Target::AprilTags(t) => (t.centers_world(), Some(t.ids)),
        }
    }

    /// Whether a distractor lying on top of the target covers (x, y).
    fn covered(&self, x: f64, y: f64) -> bool {
        self.above.iter().any(|o| {
            let (lx, ly) = o.frame.to_local(x as f32, y as f32);
            o.sd(lx, ly) < 0.0
        })
    }
}

// ---------------------------------------------------------------- renderer

/// Camera motion during the exposure, for motion blur.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Camera twist in the camera frame: (vx, vy, vz) m/s, (ωx, ωy, ωz) rad/s.
    pub twist: [f64; 6],
    /// Exposure time (s); the image integrates poses over
    /// [−exposure/2, +exposure/2] around the given pose.
    pub exposure_s: f64,
}

/// Per-frame options.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameOptions {
    /// Frame counter: seeds the sensor noise so consecutive frames differ
    /// while any frame stays reproducible.
    pub frame_index: u64,
    /// Motion blur, if any.
    pub motion: Option<Motion>,
}

/// Renders scenes for one camera. Holds the precomputed pixel rays and the
/// scratch buffers, so rendering allocates nothing per frame.
#[derive(Debug, Clone)]
pub struct Renderer {
    model: CameraModel,
    /// Ray (x, y) through each pixel centre and the pixel's normalised
    /// squared radius (for vignetting).
    centers: Vec<[f32; 3]>,
    /// Rays through pixel corners, (W+1) × (H+1), for supersampling.
    corners: Vec<[f32; 2]>,
    /// World footprint per unit distance of one pixel, with a safety factor.
    pix: f32,
    /// Normalised squared radius of each pixel centre (vignetting).
    r2: Vec<f32>,
    /// The centre rays' x and y again, contiguous (for SIMD loads).
    rx: Vec<f32>,
    ry: Vec<f32>,
    /// Motion-blur accumulator, each row planar as `row`.
    acc: Vec<f32>,
    /// One row of linear RGB, planar: W red values, W green, W blue.
    row: Vec<f32>,
    lut: Vec<u8>,
    /// The same table as 32-bit entries, for SIMD gathers.
    lut32: Vec<i32>,
    /// Use the SIMD kernels where the CPU has them (default; tests compare
    /// against the scalar path).
    simd: bool,
    /// One row scratch buffer per extra render thread (empty: render on
    /// the calling thread only).
    spare_rows: Vec<Vec<f32>>,
}

/// The sensor stage: vignetting, noise, sRGB response, for one frame.
pub(super) struct Finish<'a> {
    pub(super) vig: f32,
    pub(super) noise_seed: u64,
    pub(super) read_noise: f32,
    pub(super) shot_noise: f32,
    pub(super) lut: &'a [u8],
    pub(super) lut32: &'a [i32],
    pub(super) simd: bool,
}

impl Finish<'_> {
    /// One pixel: `idx` is its index in the image (seeds its noise).
    #[inline(always)]
    fn pixel(&self, idx: usize, rgb: [f32; 3], r2: f32, px: &mut [u8]) {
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
    fn row(&self, base: usize, rgb: &[f32], r2: &[f32], out: &mut [u8]) {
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

const LUT_N: usize = 4096;

fn srgb_lut() -> Vec<u8> {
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

impl Renderer {
    /// Precompute the rays of `intrinsics` with `distortion` (zero for a
    /// pinhole).
    pub fn new(intrinsics: Intrinsics, distortion: Distortion) -> Result<Self, RenderError> {
        if !intrinsics.is_valid() {
            return Err(RenderError::InvalidIntrinsics(intrinsics));
        }
        let model = CameraModel {
            intrinsics,
            distortion,
        };
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        let rmax2 = ((w * w + h * h) as f64) / 4.0;
        let mut centers = Vec::with_capacity(w * h);
        let mut r2s = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                let (u, v) = (i as f64 + 0.5, j as f64 + 0.5);
                let r = model.pixel_ray(u, v);
                let r2 = ((u - intrinsics.u0).powi(2) + (v - intrinsics.v0).powi(2)) / rmax2;
                centers.push([r.x as f32, r.y as f32, r2 as f32]);
                r2s.push(r2 as f32);
            }
        }
        let mut corners = Vec::with_capacity((w + 1) * (h + 1));
        for j in 0..=h {
            for i in 0..=w {
                let r = model.pixel_ray(i as f64, j as f64);
                corners.push([r.x as f32, r.y as f32]);
            }
        }
        let rx = centers.iter().map(|c| c[0]).collect();
        let ry = centers.iter().map(|c| c[1]).collect();
        let stretch = if distortion.is_zero() { 1.0 } else { 1.5 };
        let pix = (stretch / intrinsics.fx.min(intrinsics.fy)) as f32;
        Ok(Self {
            model,
            centers,
            corners,
            pix,
            rx,
            ry,
            r2: r2s,
            acc: vec![0.0; 3 * w * h],
            row: vec![0.0; 3 * w],
            lut: srgb_lut(),
            lut32: srgb_lut().into_iter().map(i32::from).collect(),
            simd: true,
            spare_rows: Vec::new(),
        })
    }

    /// Turn the SIMD kernels off (or back on). They give bit-identical
    /// images; this exists so tests can check exactly that.
    #[doc(hidden)]
    pub fn set_simd(&mut self, on: bool) {
        self.simd = on;
    }

    /// The camera model.
    pub fn model(&self) -> &CameraModel {
        &self.model
    }

    /// Intrinsics (image size included).
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.model.intrinsics
    }

    /// Ground truth for `scene` seen from `pose` (camera in the world),
    /// without rendering.
    pub fn ground_truth(&self, scene: &Scene, pose: &Isometry3<f64>) -> GroundTruth {
        let (world, ids) = scene.truth_points();
        truth::compute(&self.model, pose, world, ids, |i| {
            ids.is_none() && scene.covered(world[i][0], world[i][1])
        })
    }

    /// Render `scene` from `pose` (camera frame in the world: z forward,
    /// x right, y down) into `out`, tightly packed RGB8 of W × H. Returns
    /// the ground truth (at the mid-exposure pose).
    ///
    /// With [`Renderer::set_threads`] above 1 the rows are shared out in
    /// chunks among that many threads; the image is bit-identical to the
    /// single-threaded one.
    pub fn render(
        &mut self,
        scene: &Scene,
        pose: &Isometry3<f64>,
        opts: &FrameOptions,
        out: &mut [u8],
    ) -> Result<GroundTruth, RenderError> {
        let k = self.model.intrinsics;
        let n = k.width as usize * k.height as usize;
        if out.len() != 3 * n {
            return Err(RenderError::BufferSize {
                expected: 3 * n,
                got: out.len(),
            });
        }
        let sensor = &scene.params.sensor;
        const STEPS: usize = 8;
        // Sub-exposure poses for motion blur, computed once per frame so
        // every band integrates exactly the same ones.
        let blur = opts.motion.map(|m| {
            let poses: [Isometry3<f64>; STEPS] = std::array::from_fn(|s| {
                let tau = ((s as f64 + 0.5) / STEPS as f64 - 0.5) * m.exposure_s;
                let t = &m.twist;
                let delta = Isometry3::new(
                    Vector3::new(t[0], t[1], t[2]) * tau,
                    Vector3::new(t[3], t[4], t[5]) * tau,
                );
                pose * delta
            });
            poses
        });
        let frame = FrameJob {
            fin: Finish {
                vig: scene.params.lighting.vignetting,
                noise_seed: hash64(scene.params.seed ^ hash64(opts.frame_index ^ 0x5E45)),
                read_noise: sensor.read_noise,
                shot_noise: sensor.shot_noise,
                lut: &self.lut,
                lut32: &self.lut32,
                simd: self.simd,
            },
            simd: self.simd,
            rays: (&self.rx, &self.ry),
            centers: &self.centers,
            corners: &self.corners,
            pix: self.pix,
            r2: &self.r2,
            k,
            scene,
            pose,
            blur: blur.as_ref(),
            jpeg: sensor.jpeg_quality,
        };
        let h = k.height as usize;
        let (row, acc) = (&mut self.row, &mut self.acc);
        if self.spare_rows.is_empty() {
            frame.band(0..h, row, acc, out);
        } else {
            frame.threaded(row, &mut self.spare_rows, acc, out);
        }
        Ok(self.ground_truth(scene, pose))
    }

    /// Render with `n` threads (the calling one and `n − 1` others spawned
    /// per frame in a [`std::thread::scope`]); 0 counts as 1. The default is
    /// 1, so a caller that does not ask gets no extra threads. Allocates the
    /// extra threads' row buffers here, not per frame (spawning a thread
    /// still costs std's own small allocations and tens of µs).
    pub fn set_threads(&mut self, n: usize) {
        let w = self.model.intrinsics.width as usize;
        self.spare_rows
            .resize_with(n.max(1) - 1, || vec![0.0; 3 * w]);
    }

    /// How many threads [`Renderer::render`] uses.
    pub fn threads(&self) -> usize {
        self.spare_rows.len() + 1
    }
}

/// Rows per work chunk in the threaded path. A multiple of 8 so the JPEG
/// stage's 8 × 8 blocks (and its 2 × 2 chroma cells) never straddle two
/// chunks, which keeps the threaded image bit-identical; small enough that
/// the threads finish together although some rows (edges, the tag) cost
/// much more than others.
const CHUNK_ROWS: usize = 8;

/// Everything one frame's rows need, shared read-only by the threads.
struct FrameJob<'a> {
    fin: Finish<'a>,
    simd: bool,
    rays: (&'a [f32], &'a [f32]),
    centers: &'a [[f32; 3]],
    corners: &'a [[f32; 2]],
    pix: f32,
    r2: &'a [f32],
    k: Intrinsics,
    scene: &'a Scene,
    pose: &'a Isometry3<f64>,
    /// The sub-exposure poses when the frame has motion blur.
    blur: Option<&'a [Isometry3<f64>; 8]>,
    jpeg: Option<u8>,
}

impl FrameJob<'_> {
    /// Render image rows `rows` into `out` (those rows' RGB8 only) using
    /// `acc` (those rows' accumulator) and the one-row scratch `row`.
    /// Every pixel depends only on its own position, so any split of the
    /// rows gives the same bytes.
    fn band(&self, rows: std::ops::Range<usize>, row: &mut [f32], acc: &mut [f32], out: &mut [u8]) {
        let w = self.k.width as usize;
        let j0 = rows.start;
        let nrows = rows.len();
        match self.blur {
            None => {
                render_pass(
                    self.simd,
                    self.rays,
                    self.centers,
                    self.corners,
                    self.pix,
                    self.k,
                    self.scene,
                    self.pose,
                    rows,
                    row,
                    |j, rgb| {
                        let base = j * w;
                        let o = (j - j0) * w;
                        self.fin.row(
                            base,
                            rgb,
                            &self.r2[base..base + w],
                            &mut out[3 * o..3 * (o + w)],
                        );
                    },
                );
            }
            Some(poses) => {
                let acc = &mut acc[..3 * nrows * w];
                acc.iter_mut().for_each(|a| *a = 0.0);
                let wt = 1.0 / poses.len() as f32;
                for p in poses {
                    render_pass(
                        self.simd,
                        self.rays,
                        self.centers,
                        self.corners,
                        self.pix,
                        self.k,
                        self.scene,
                        p,
                        rows.clone(),
                        row,
                        |j, rgb| {
                            let o = 3 * (j - j0) * w;
                            for (a, c) in acc[o..o + 3 * w].iter_mut().zip(rgb) {
                                *a += c * wt;
                            }
                        },
                    );
                }
                for r in 0..nrows {
                    let (base, o) = ((j0 + r) * w, r * w);
                    self.fin.row(
                        base,
                        &acc[3 * o..3 * (o + w)],
                        &self.r2[base..base + w],
                        &mut out[3 * o..3 * (o + w)],
                    );
                }
            }
        }
        if let Some(q) = self.jpeg {
            super::jpeg::quantise(&mut out[..3 * nrows * w], w, nrows, q);
        }
    }

    /// All rows, in chunks of [`CHUNK_ROWS`] handed out from one shared
    /// iterator to the calling thread (scratch `row`) and one spawned
    /// thread per entry of `spare_rows`. Each chunk is a disjoint
    /// `chunks_mut` slice of `out` and `acc`, so no two threads ever touch
    /// the same bytes.
    fn threaded(
        &self,
        row: &mut [f32],
        spare_rows: &mut [Vec<f32>],
        acc: &mut [f32],
        out: &mut [u8],
    ) {
        let w = self.k.width as usize;
        let work = std::sync::Mutex::new(
            out.chunks_mut(3 * w * CHUNK_ROWS)
                .zip(acc.chunks_mut(3 * w * CHUNK_ROWS))
                .enumerate(),
        );
        let worker = |row: &mut [f32]| {
            loop {
                // A poisoned lock means another worker panicked; the scope
                // re-raises that panic, so just keep the iterator going.
                let next = work
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .next();
                let Some((c, (o, a))) = next else { break };
                let j0 = c * CHUNK_ROWS;
                self.band(j0..j0 + o.len() / (3 * w), row, a, o);
            }
        };
        let worker = &worker;
        std::thread::scope(|s| {
            for r in spare_rows.iter_mut() {
                s.spawn(move || worker(r));
            }
            worker(row);
        });
    }
}

/// Pixel `i` of a planar row (W red values, W green, W blue) set to `c`.
#[inline(always)]
fn put(row: &mut [f32], i: usize, c: [f32; 3]) {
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
#[allow(clippy::too_many_arguments)]
fn render_pass(
    simd: bool,
    rays: (&[f32], &[f32]),
    centers: &[[f32; 3]],
    corners: &[[f32; 2]],
    pix: f32,
    k: Intrinsics,
    scene: &Scene,
    pose: &Isometry3<f64>,
    rows: std::ops::Range<usize>,
    row: &mut [f32],
    on_row: impl FnMut(usize, &[f32]),
) {
    #[cfg(target_arch = "x86_64")]
    if simd && std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe {
            render_pass_avx2(
                rays, centers, corners, pix, k, scene, pose, rows, row, on_row,
            )
        };
        return;
    }
    render_pass_impl::<false>(
        rays, centers, corners, pix, k, scene, pose, rows, row, on_row,
    );
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn render_pass_avx2(
    rays: (&[f32], &[f32]),
    centers: &[[f32; 3]],
    corners: &[[f32; 2]],
    pix: f32,
    k: Intrinsics,
    scene: &Scene,
    pose: &Isometry3<f64>,
    rows: std::ops::Range<usize>,
    row: &mut [f32],
    on_row: impl FnMut(usize, &[f32]),
) {
    render_pass_impl::<true>(
        rays, centers, corners, pix, k, scene, pose, rows, row, on_row,
    );
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn render_pass_impl<const AVX2: bool>(
    rays: (&[f32], &[f32]),
    centers: &[[f32; 3]],
    corners: &[[f32; 2]],
    pix: f32,
    k: Intrinsics,
    scene: &Scene,
    pose: &Isometry3<f64>,
    rows: std::ops::Range<usize>,
    row: &mut [f32],
    mut on_row: impl FnMut(usize, &[f32]),
) {
    let w = k.width as usize;
    #[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
    let (rx, ry) = rays;
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let rm: [[f32; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)] as f32));
    let t = pose.translation.vector;
    let (cx, cy, cz) = (t.x as f32, t.y as f32, t.z as f32);
    let background = [0.05f32, 0.05, 0.06];
    // Intersection of the camera ray (x, y, 1) with the table.
    let hit = |x: f32, y: f32| -> Option<(f32, f32, f32, f32)> {
        let dx = rm[0][0] * x + rm[0][1] * y + rm[0][2];
        let dy = rm[1][0] * x + rm[1][1] * y + rm[1][2];
        let dz = rm[2][0] * x + rm[2][1] * y + rm[2][2];
        if dz >= -1e-6 || cz <= 0.0 {
            return None;
        }
        let s = -cz / dz;
        Some((cx + s * dx, cy + s * dy, s, dz))
    };
    const SUB: [f32; 4] = [0.125, 0.375, 0.625, 0.875];
    /// Pixels per span: spans whose footprint on the table meets no shape
    /// take the table-only path.
    const SPAN: usize = 8;
    let (mut xs, mut ys, mut fps) = ([0.0f32; SPAN], [0.0f32; SPAN], [0.0f32; SPAN]);
    #[cfg(target_arch = "x86_64")]
    let view = scene.table_view();
    #[cfg(target_arch = "x86_64")]
    let bag_view = scene.bag_view();
    #[cfg(target_arch = "x86_64")]
    let hit_pose = super::simd::HitPose {
        rm,
        c: [cx, cy, cz],
        pix,
    };
    for j in rows {
        let mut next = 0;
        while next < w {
            let i0 = next;
            next += SPAN;
            // A run of spans far from every shape: the fused table kernel.
            #[cfg(target_arch = "x86_64")]
            if AVX2 && cz > 0.0 && i0 + SPAN <= w {
                let b = j * w;
                // SAFETY: AVX2 is true only in the copy of this loop that
                // `render_pass` runs after detecting AVX2; cz > 0.
                let done = unsafe {
                    super::simd::table_run(
                        &view,
                        bag_view.as_ref(),
                        &hit_pose,
                        &rx[b + i0..b + w],
                        &ry[b + i0..b + w],
                        row,
                        i0,
                    )
                };
                if done > 0 {
                    next = i0 + done;
                    continue;
                }
            }
            let n = SPAN.min(w - i0);
            let mut area = Bbox::EMPTY;
            let mut fp_max = 0.0f32;
            let mut all_hit = true;
            #[allow(unused_mut)]
            let mut k_hit = 0;
            #[cfg(target_arch = "x86_64")]
            if AVX2 && cz > 0.0 {
                while k_hit + 8 <= n {
                    let b = j * w + i0 + k_hit;
                    // SAFETY: AVX2 is true only in the copy of this loop that
                    // `render_pass` runs after detecting AVX2; cz > 0.
                    let (all, bb, fpm) = unsafe {
                        super::simd::hit8(
                            &hit_pose,
                            &rx[b..b + 8],
                            &ry[b..b + 8],
                            &mut xs[k_hit..k_hit + 8],
                            &mut ys[k_hit..k_hit + 8],
                            &mut fps[k_hit..k_hit + 8],
                        )
                    };
                    all_hit &= all;
                    area.x0 = area.x0.min(bb[0]);
                    area.y0 = area.y0.min(bb[1]);
                    area.x1 = area.x1.max(bb[2]);
                    area.y1 = area.y1.max(bb[3]);
                    fp_max = fp_max.max(fpm);
                    k_hit += 8;
                }
            }
            for k in k_hit..n {
                let c = centers[j * w + i0 + k];
                match hit(c[0], c[1]) {
                    Some((x, y, s, dz)) => {
                        let len2 = c[0] * c[0] + c[1] * c[1] + 1.0;
                        let fp = s * pix * len2 / -dz;
                        (xs[k], ys[k], fps[k]) = (x, y, fp);
                        // Plain compares: f32::min/max's NaN handling
                        // cost a tenth of the frame here.
                        if x < area.x0 {
                            area.x0 = x;
                        }
                        if x > area.x1 {
                            area.x1 = x;
                        }
                        if y < area.y0 {
                            area.y0 = y;
                        }
                        if y > area.y1 {
                            area.y1 = y;
                        }
                        if fp > fp_max {
                            fp_max = fp;
                        }
                    }
                    None => {
                        (xs[k], ys[k], fps[k]) = (f32::NAN, f32::NAN, f32::NAN);
                        all_hit = false;
                    }
                }
            }
            if all_hit && scene.only_table(&area, fp_max) {
                #[allow(unused_mut)]
                let mut k0 = 0;
                #[cfg(target_arch = "x86_64")]
                if AVX2 {
                    // SPAN is 8: one group, written straight into the row.
                    if n == 8 {
                        // SAFETY: AVX2 is true only in the copy of this loop
                        // that `render_pass` runs after detecting AVX2.
                        if unsafe { super::simd::table8(&view, &xs, &ys, &fps, row, i0) } {
                            k0 = 8;
                        }
                    }
                }
                for k in k0..n {
                    put(row, i0 + k, scene.sample_table(xs[k], ys[k], fps[k]));
                }
                continue;
            }
            // Deep inside the tea bag, nothing on top: the bag kernel.
            #[cfg(target_arch = "x86_64")]
            if AVX2
                && n == 8
                && all_hit
                && let Some(bv) = &bag_view
                && scene.nothing_above(&area, fp_max)
            {
                let g = |a: &[f32; SPAN]| -> [f32; 8] { std::array::from_fn(|q| a[q]) };
                let mut rgb = [[0.0f32; 3]; 8];
                // SAFETY: AVX2 is true only in the copy of this loop that
                // `render_pass` runs after detecting AVX2.
                if unsafe {
                    super::simd::bag8(
                        &view,
                        bv,
                        scene.only_bag(&area, fp_max),
                        false,
                        &g(&xs),
                        &g(&ys),
                        &g(&fps),
                        &mut rgb,
                    )
                } {
                    for (k, c) in rgb.into_iter().enumerate() {
                        put(row, i0 + k, c);
                    }
                    continue;
                }
            }
            for k in 0..n {
                let (x, y, fp) = (xs[k], ys[k], fps[k]);
                let i = i0 + k;
                if x.is_nan() {
                    put(row, i, background);
                    continue;
                }
                let (rgb, near) = scene.sample(x, y, fp);
                if near >= fp {
                    put(row, i, rgb);
                    continue;
                }
                // Near an edge: 4 × 4 supersampling with rays interpolated
                // between the pixel's corner rays.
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
                    match hit(rx, ry) {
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
                #[allow(unused_mut)]
                let mut done = false;
                // On the tea bag's outline with nothing else near: the bag
                // kernel, each lane bag or ring.
                #[cfg(target_arch = "x86_64")]
                if AVX2
                    && sub_all
                    && let Some(bv) = &bag_view
                    && scene.nothing_above(&sub_area, fq)
                    && scene.only_bag(&sub_area, fq)
                {
                    let h8 =
                        |a: &[f32; 16], o: usize| -> [f32; 8] { std::array::from_fn(|q| a[o + q]) };
                    let (mut lo, mut hi) = ([[0.0f32; 3]; 8], [[0.0f32; 3]; 8]);
                    let f8 = [fq; 8];
                    // SAFETY: AVX2 is true only in the copy of this loop that
                    // `render_pass` runs after detecting AVX2.
                    done = unsafe {
                        super::simd::bag8(
                            &view,
                            bv,
                            true,
                            true,
                            &h8(&sx, 0),
                            &h8(&sy, 0),
                            &f8,
                            &mut lo,
                        ) && super::simd::bag8(
                            &view,
                            bv,
                            true,
                            true,
                            &h8(&sx, 8),
                            &h8(&sy, 8),
                            &f8,
                            &mut hi,
                        )
                    };
                    if done {
                        cols[..8].copy_from_slice(&lo);
                        cols[8..].copy_from_slice(&hi);
                    }
                }
                if !done {
                    for (q, c) in cols.iter_mut().enumerate() {
                        *c = if sx[q].is_nan() {
                            background
                        } else {
                            scene.sample_at(sx[q], sy[q], fq).0
                        };
                    }
                }
                let mut sum = [0.0f32; 3];
                for col in cols {
                    sum[0] += col[0];
                    sum[1] += col[1];
                    sum[2] += col[2];
                }
                put(row, i, scale3(sum, 1.0 / 16.0));
            }
        }
        on_row(j, row);
    }
}
