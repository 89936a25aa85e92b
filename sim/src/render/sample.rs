//! The scene at a table point: albedo, light, and the span tests that let
//! the pass skip shape tests.

use super::compile::Scene;
use super::geom::{Bbox, dist_segment, mix, scale3, sd_round_rect, smoothstep, soft_exp_neg};
use super::objects::{BagGeom, ReliefGeom, Shape, TargetGeom};
use super::scene::{SceneParams, Target};
use super::view::{AO_REACH, BagView, TableSplat, TableView, tex_masks};

impl Scene {
    /// The parameters this scene was built from.
    pub fn params(&self) -> &SceneParams {
        &self.params
    }

    /// Table albedo; `fp` is the pixel footprint (m) and picks the mip
    /// level (no texture shimmer in distant views, and less memory traffic).
    #[inline(always)]
    pub(super) fn table_albedo(&self, x: f32, y: f32, fp: f32) -> [f32; 3] {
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
    pub(super) fn light(&self, x: f32, y: f32) -> [f32; 3] {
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
    pub(super) fn sample_at(&self, x: f32, y: f32, fp: f32) -> ([f32; 3], f32) {
        self.sample(x, y, fp)
    }

    #[inline(always)]
    pub(super) fn sample(&self, x: f32, y: f32, fp: f32) -> ([f32; 3], f32) {
        let (alb, near) = self.albedo(x, y, fp);
        let l = self.light(x, y);
        ([alb[0] * l[0], alb[1] * l[1], alb[2] * l[2]], near)
    }

    #[inline(always)]
    pub(super) fn albedo(&self, x: f32, y: f32, fp: f32) -> ([f32; 3], f32) {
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
                        return match &b.relief {
                            None => (col, near),
                            Some(r) => (scale3(col, r.shade(lx, ly)), near),
                        };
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
    pub(super) fn only_table(&self, area: &Bbox, fp: f32) -> bool {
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
    pub(super) fn bag_view(&self) -> Option<BagView<'_>> {
        match &self.target {
            TargetGeom::Bag(b) => Some(BagView {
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
    pub(super) fn only_bag(&self, area: &Bbox, fp: f32) -> bool {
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
    pub(super) fn nothing_above(&self, area: &Bbox, fp: f32) -> bool {
        !self.above.iter().any(|o| area.overlaps(&o.bbox, fp))
    }

    /// [`Scene::sample`] where [`Scene::only_table`] holds.
    #[inline(always)]
    pub(super) fn sample_table(&self, x: f32, y: f32, fp: f32) -> [f32; 3] {
        let alb = self.table_albedo(x, y, fp);
        let l = self.light(x, y);
        [alb[0] * l[0], alb[1] * l[1], alb[2] * l[2]]
    }

    /// The four ground-truth points in the world with their tag ids.
    pub(super) fn truth_points(&self) -> ([[f64; 3]; 4], Option<[u32; 4]>) {
        let ids = match &self.params.target {
            Target::TeaBag(_) => None,
            Target::AprilTags(t) => Some(t.ids),
        };
        (self.params.truth_points(), ids)
    }

    /// The tea bag when it has a 3-D shape (renderer v4): rays must then
    /// be intersected with its height field, which only the scalar pass
    /// does.
    pub(super) fn relief_bag(&self) -> Option<(&BagGeom, &ReliefGeom)> {
        match &self.target {
            TargetGeom::Bag(b) => b.relief.as_ref().map(|r| (&**b, r)),
            TargetGeom::Tags(_) => None,
        }
    }

    /// Whether a distractor lying on top of the target covers (x, y).
    pub(super) fn covered(&self, x: f64, y: f64) -> bool {
        self.above.iter().any(|o| {
            let (lx, ly) = o.frame.to_local(x as f32, y as f32);
            o.sd(lx, ly) < 0.0
        })
    }
}
