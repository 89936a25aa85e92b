//! Compiled shapes: distractors, the tea bag (paper, string, tag) and the
//! AprilTag sheet, each with its frame and bounding box.

use std::sync::Arc;

use super::geom::{Bbox, Local, mix, scale3, sd_round_rect, smoothstep};
use super::look::Relief;
use super::scene::Pattern;
use super::texture::{Texture, value_noise};

#[derive(Debug, Clone, Copy)]
pub(super) enum Shape {
    RoundRect { hx: f32, hy: f32, r: f32 },
    Disc { r: f32 },
    Capsule { h: f32, r: f32 },
}

#[derive(Debug, Clone)]
pub(super) struct Obj {
    pub(super) frame: Local,
    pub(super) shape: Shape,
    pub(super) bbox: Bbox,
    pub(super) color: [f32; 3],
    pub(super) color2: [f32; 3],
    pub(super) pattern: Pattern,
    pub(super) seed: u64,
    /// A photo printed over the whole object (replaces `pattern`).
    pub(super) photo: Option<ObjPhoto>,
}

/// A distractor's photo and its albedo scale.
#[derive(Debug, Clone)]
pub(super) struct ObjPhoto {
    pub(super) tex: Arc<Texture>,
    pub(super) tint: [f32; 3],
}

impl Obj {
    /// Half extents of the shape's bounding rectangle in its own frame
    /// (the rectangle a photo is stretched over).
    pub(super) fn half_extent(&self) -> [f32; 2] {
        match self.shape {
            Shape::RoundRect { hx, hy, .. } => [hx, hy],
            Shape::Disc { r } => [r, r],
            Shape::Capsule { h, r } => [h + r, r],
        }
    }

    #[inline]
    pub(super) fn sd(&self, lx: f32, ly: f32) -> f32 {
        match self.shape {
            Shape::RoundRect { hx, hy, r } => sd_round_rect(lx, ly, hx, hy, r),
            Shape::Disc { r } => (lx * lx + ly * ly).sqrt() - r,
            Shape::Capsule { h, r } => {
                let qx = (lx.abs() - h).max(0.0);
                (qx * qx + ly * ly).sqrt() - r
            }
        }
    }

    pub(super) fn albedo(&self, lx: f32, ly: f32, detail: &Texture) -> [f32; 3] {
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
            (None, Pattern::Cup) => {
                // From above: a bright rim (8 % of the radius), the inner
                // wall in shade, the drink (`color2`, darkened) at the bottom.
                let [r, _] = self.half_extent();
                let d = (lx * lx + ly * ly).sqrt() / r;
                let rim = smoothstep(0.86, 0.9, d);
                let wall = smoothstep(0.6, 0.86, d);
                let drink = scale3(self.color2, 0.35);
                mix(mix(drink, scale3(self.color, 0.6), wall), self.color, rim)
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
pub(super) struct BagGeom {
    pub(super) frame: Local,
    pub(super) hl: f32,
    pub(super) hw: f32,
    pub(super) r: f32,
    pub(super) tex: Texture,
    pub(super) texel_per_m: f32,
    pub(super) bbox: Bbox,
    /// Contact-shadow offset in the bag frame (shadow falls away from the light).
    pub(super) ao_shift: [f32; 2],
    /// The string's segments, lane-parallel for [`Segments::dist2_min`].
    pub(super) segments: Segments,
    /// Around the string and the tag (and the bag): gates the tag test.
    pub(super) string_bbox: Bbox,
    /// Around the string's points only: gates the segment distances.
    pub(super) cord_bbox: Bbox,
    /// Around each segment of the string (its two points' boxes): a point
    /// outside all of them (by more than its footprint) is more than 2 mm
    /// from the string, so the string neither covers it nor puts an edge
    /// within its footprint.
    pub(super) seg_bboxes: Vec<Bbox>,
    pub(super) string_color: [f32; 3],
    pub(super) tag: Option<(Obj, [f32; 3])>,
    /// The paper pillow's 3-D shape (renderer v4), if any.
    pub(super) relief: Option<ReliefGeom>,
}

/// A renderer-v4 bag's height field and the light that shades it.
#[derive(Debug, Clone)]
pub(super) struct ReliefGeom {
    pub(super) relief: Relief,
    /// Half sizes and seal width (m), as `Relief::height` takes them.
    pub(super) hl: f64,
    pub(super) hw: f64,
    pub(super) seal: f64,
    /// The highest the paper gets (m).
    pub(super) hmax: f32,
    /// The highest the paper gets on the outline (m): how far a
    /// silhouette can be displaced, times the ray's slope.
    pub(super) outline_hmax: f32,
    /// Direction towards the lamp in the bag frame (unit).
    pub(super) to_light: [f32; 3],
    /// Share of the directional light in the total.
    pub(super) directional_share: f32,
}

impl ReliefGeom {
    /// Height of the paper at bag-frame (lx, ly); 0 outside the outline.
    #[inline]
    pub(super) fn height(&self, lx: f32, ly: f32, inside: bool) -> f32 {
        if inside {
            self.relief
                .height(f64::from(lx), f64::from(ly), self.hl, self.hw, self.seal)
                as f32
        } else {
            0.0
        }
    }

    /// Relative brightness of the paper at (lx, ly): Lambert's law on the
    /// height field's normal against the flat paper's, for the directional
    /// share of the light.
    pub(super) fn shade(&self, lx: f32, ly: f32) -> f32 {
        const E: f32 = 0.0003;
        let h = |x: f32, y: f32| self.height(x, y, true);
        let gx = (h(lx + E, ly) - h(lx - E, ly)) / (2.0 * E);
        let gy = (h(lx, ly + E) - h(lx, ly - E)) / (2.0 * E);
        let n = [-gx, -gy, 1.0];
        let len = (n[0] * n[0] + n[1] * n[1] + 1.0).sqrt();
        let l = self.to_light;
        let cos = ((n[0] * l[0] + n[1] * l[1] + n[2] * l[2]) / len).max(0.0);
        1.0 - self.directional_share + self.directional_share * cos / l[2]
    }
}

impl BagGeom {
    /// Whether the string can matter anywhere in `area` (footprint `fp`):
    /// some segment's box, widened by `fp`, meets it. Where it does not,
    /// every point is over 2 mm − rounding from the cord, so `albedo`'s
    /// cord test finds neither a hit nor an edge within the footprint.
    #[inline]
    pub(super) fn near_cord(&self, area: &Bbox, fp: f32) -> bool {
        area.overlaps(&self.cord_bbox, fp) && self.seg_bboxes.iter().any(|s| area.overlaps(s, fp))
    }
}

/// Up to [`Segments::N`] segments of a polyline, one array per quantity
/// so that [`Segments::dist2_min`] runs lane-parallel.
#[derive(Debug, Clone)]
pub(super) struct Segments {
    /// Start points.
    pub(super) ax: [f32; Segments::N],
    pub(super) ay: [f32; Segments::N],
    /// Start-to-end vectors.
    pub(super) bx: [f32; Segments::N],
    pub(super) by: [f32; Segments::N],
    /// `(bx² + by²).max(1e-12)`, as `dist2_segment` computes it.
    pub(super) den: [f32; Segments::N],
}

impl Segments {
    pub(super) const N: usize = 16;

    /// The segments between consecutive `points`; unused lanes repeat the
    /// last segment (a minimum is unchanged by a repeat). No points: zeros
    /// (never queried: the empty cord box holds no point).
    pub(super) fn new(points: &[[f32; 2]]) -> Self {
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
    pub(super) fn dist2_min(&self, px: f32, py: f32) -> f32 {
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
pub(super) struct TagsGeom {
    pub(super) sheet: Local,
    pub(super) half: [f32; 2],
    pub(super) bbox: Bbox,
    pub(super) centers: [[f32; 2]; 4],
    pub(super) patterns: [[[bool; 10]; 10]; 4],
    pub(super) cell: f32,
    pub(super) paper: [f32; 3],
}

#[derive(Debug, Clone)]
pub(super) enum TargetGeom {
    Bag(Box<BagGeom>),
    Tags(Box<TagsGeom>),
}
