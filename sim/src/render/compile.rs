//! Scene compilation: [`SceneParams`] to textures and prepared shapes.

use std::sync::Arc;

use super::RenderError;
use super::apriltag::tag36h11_pattern;
use super::geom::{Bbox, Local, scale3};
use super::look::Relief;
use super::materials::{bag_texture, detail_texture, table_texture, white_balance};
use super::objects::{BagGeom, Obj, ObjPhoto, ReliefGeom, Segments, Shape, TagsGeom, TargetGeom};
use super::photo::PhotoBank;
use super::scene::{
    AprilTagParams, BagParams, DistractorShape, Pattern, PhotoRef, SceneParams, Shadow, Target,
};
use super::texture::{Texture, hash64};
use super::view::ShadowGeom;

/// A scene compiled for rendering: textures generated, shapes prepared.
/// Build once per scene (milliseconds), render many frames from it.
#[derive(Debug, Clone)]
pub struct Scene {
    pub(super) params: SceneParams,
    /// Mip levels of the table texture (full, 1/2, 1/4 resolution).
    pub(super) table: Vec<Texture>,
    pub(super) table_texel_per_m: f32,
    pub(super) table_origin: [f32; 2],
    /// cos, sin of the grain angle.
    pub(super) table_rot: [f32; 2],
    pub(super) detail: Texture,
    /// See [`TableView::detail_r`].
    pub(super) detail_r: Vec<u8>,
    pub(super) detail_gain: f32,
    pub(super) target: TargetGeom,
    pub(super) above: Vec<Obj>,
    pub(super) below: Vec<Obj>,
    /// Union of every box [`Scene::only_table`] tests (shapes above and
    /// below, the target's, its tag's and its cord's): an area that misses
    /// it, widened by the larger margin, misses each of them.
    pub(super) shapes_bbox: Bbox,
    /// The boxes whose union is `shapes_bbox`, one by one, bar the tea
    /// bag's (`bag_bbox`).
    pub(super) shape_boxes: Vec<Bbox>,
    pub(super) bag_bbox: Option<Bbox>,
    pub(super) shadow: Option<ShadowGeom>,
    pub(super) ambient: f32,
    pub(super) directional: f32,
    pub(super) hotspot: [f32; 2],
    pub(super) hotspot_inv_r2: f32,
    pub(super) hotspot_gain: f32,
    pub(super) gain: [f32; 3],
}

/// The photo bank a scene takes its photos from, if any.
#[derive(Clone, Copy)]
struct Photos<'a>(Option<&'a PhotoBank>);

impl Photos<'_> {
    /// The photo `r` names; `field` says which scene parameter named it.
    fn get(&self, field: String, r: &PhotoRef) -> Result<Arc<Texture>, RenderError> {
        self.0
            .and_then(|b| b.get(&r.name))
            .cloned()
            .ok_or_else(|| RenderError::MissingPhoto {
                field,
                name: r.name.clone(),
                hint: if self.0.is_none() {
                    " (no photo bank given)"
                } else {
                    ""
                },
            })
    }
}

fn bad(field: &'static str, value: f64) -> RenderError {
    RenderError::InvalidScene { field, value }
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
        let photos = Photos(photos);
        let (table, table_texel_per_m) = table_mips(params, photos)?;
        let seed = params.seed;
        let target = match &params.target {
            Target::TeaBag(b) => TargetGeom::Bag(Box::new(compile_bag(params, b)?)),
            Target::AprilTags(t) => TargetGeom::Tags(Box::new(compile_tags(t)?)),
        };
        let (above, below) = compile_distractors(params, photos)?;
        let shadow = params.shadow.as_ref().map(compile_shadow);
        let l = &params.lighting;
        let wb = white_balance(l.color_temp_k);
        let tint = params.look.as_ref().map_or([1.0; 3], |l| l.light_tint);
        let gain = match &params.look {
            None => wb.map(|w| w * l.exposure.max(0.0)),
            Some(_) => std::array::from_fn(|c| wb[c] * l.exposure.max(0.0) * tint[c].max(0.0)),
        };
        let detail = detail_texture(hash64(seed ^ 0xDE7A));
        let detail_r = detail.data.iter().map(|t| t[0]).chain([0; 3]).collect();
        let (shape_boxes, bag_bbox, shapes_bbox) = shape_boxes(&target, &above, &below);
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
}

/// The table texture's three mip levels and its texels per metre.
fn table_mips(
    params: &SceneParams,
    photos: Photos<'_>,
) -> Result<(Vec<Texture>, f32), RenderError> {
    let (table0, table_texel_per_m) = match &params.table.photo {
        None => table_texture(params),
        Some(r) => {
            if !(r.size_m > 0.01 && r.size_m < 100.0) {
                return Err(bad("table.photo.size_m", r.size_m));
            }
            let t = photos.get("table.photo".into(), r)?;
            (
                super::photo::table_texture(&t, r.tint),
                t.w as f32 / r.size_m as f32,
            )
        }
    };
    let table1 = table0.half();
    let table2 = table1.half();
    Ok((vec![table0, table1, table2], table_texel_per_m))
}

/// The tea bag's outline, paper texture, string and tag.
fn compile_bag(params: &SceneParams, b: &BagParams) -> Result<BagGeom, RenderError> {
    let seed = params.seed;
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
    let (tex, texel_per_m) = bag_texture(b, seed, params.look.as_ref())?;
    let relief = params
        .look
        .as_ref()
        .and_then(|l| l.relief.as_ref())
        .map(|r| relief_geom(params, b, r));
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
            let ly = start[1] + (end[1] - start[1]) * s + bow * (s * std::f32::consts::PI).sin();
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
    Ok(BagGeom {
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
        relief,
    })
}

/// The height field of a v4 bag and its light: the lamp at the lighting's
/// azimuth, 50° above the table.
fn relief_geom(params: &SceneParams, b: &BagParams, r: &Relief) -> ReliefGeom {
    let l = &params.lighting;
    let az = (l.azimuth - b.yaw) as f32;
    let el = 50f32.to_radians();
    let (a, d) = (l.ambient.max(0.0), l.directional.max(0.0));
    ReliefGeom {
        relief: r.clone(),
        hl: b.length / 2.0,
        hw: b.width / 2.0,
        seal: b.seal_width,
        hmax: r.max_height() as f32,
        outline_hmax: r.max_outline_height() as f32,
        to_light: [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()],
        directional_share: if a + d > 0.0 { d / (a + d) } else { 0.0 },
    }
}

/// The AprilTag sheet.
fn compile_tags(t: &AprilTagParams) -> Result<TagsGeom, RenderError> {
    if !(t.tag_size > 0.005 && t.spacing > t.tag_size * 1.25) {
        return Err(bad("apriltags.spacing", t.spacing));
    }
    let mut patterns = [[[false; 10]; 10]; 4];
    for (k, id) in t.ids.iter().enumerate() {
        patterns[k] = tag36h11_pattern(*id).ok_or(bad("apriltags.ids", f64::from(*id)))?;
    }
    let h = (t.spacing / 2.0) as f32;
    let cell = t.tag_size as f32 / 8.0;
    let half = [h + 7.0 * cell, h + 7.0 * cell];
    let sheet = Local::new(t.center, t.yaw);
    let center = [t.center[0] as f32, t.center[1] as f32];
    Ok(TagsGeom {
        sheet,
        half,
        bbox: Bbox::around(center, half[0] * std::f32::consts::SQRT_2 + 0.002),
        centers: [[-h, -h], [h, -h], [h, h], [-h, h]],
        patterns,
        cell,
        paper: [0.82, 0.82, 0.8],
    })
}

/// The distractors, split into those above the target and those below.
fn compile_distractors(
    params: &SceneParams,
    photos: Photos<'_>,
) -> Result<(Vec<Obj>, Vec<Obj>), RenderError> {
    let seed = params.seed;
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
            DistractorShape::Disc { radius } => (Shape::Disc { r: radius as f32 }, radius as f32),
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
                tex: photos.get(format!("distractors[{i}].photo"), r)?,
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
    Ok((above, below))
}

/// The cast shadow's capsule and box.
fn compile_shadow(s: &Shadow) -> ShadowGeom {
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
}

/// Every box `Scene::albedo` tests, bar the string's (within it only the
/// tag's and the cord's matter) and the tea bag's; the bag's box; and the
/// union of all of them.
fn shape_boxes(
    target: &TargetGeom,
    above: &[Obj],
    below: &[Obj],
) -> (Vec<Bbox>, Option<Bbox>, Bbox) {
    let mut shape_boxes: Vec<Bbox> = above.iter().chain(below).map(|o| o.bbox).collect();
    let mut bag_bbox = None;
    match target {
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
    (shape_boxes, bag_bbox, shapes_bbox)
}
