//! What the SIMD kernels read of a compiled scene and of the sensor stage.
//!
//! Shared by the scalar code that builds these views and the AVX2 kernels
//! ([`super::simd`]) that consume them, in a module of their own so that
//! neither side imports the other's internals.

use super::geom::Bbox;
use super::texture::Texture;

/// How far (m) the soft contact shadow of a flat object reaches on the table.
pub(super) const AO_REACH: f32 = 0.005;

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
pub(super) fn tex_masks(t: &Texture) -> [[i32; 8]; 3] {
    [
        [(t.w - 1) as i32; 8],
        [(t.h - 1) as i32; 8],
        [(t.w >> 2) as i32; 8],
    ]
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

/// What the bag-interior kernel reads of the tea bag.
#[derive(Debug, Clone, Copy)]
pub(super) struct BagView<'a> {
    /// Centre x, y and cos, sin of the yaw (world → bag frame).
    pub(super) frame: [f32; 4],
    pub(super) hl: f32,
    pub(super) hw: f32,
    pub(super) r: f32,
    pub(super) tex: &'a Texture,
    pub(super) texel_per_m: f32,
    /// Contact-shadow offset in the bag frame.
    pub(super) ao_shift: [f32; 2],
    /// The bag's box (x0, y0, x1, y1): contact shadow only inside it.
    pub(super) bbox: [f32; 4],
}
