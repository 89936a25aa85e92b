//! The renderer: one camera's precomputed rays and scratch buffers.

use nalgebra::{Isometry3, Vector3};

use super::camera_model::{CameraModel, Intrinsics};
use super::compile::Scene;
use super::frame::FrameJob;
use super::pass::Rays;
use super::sensor::srgb_lut;
use super::texture::hash64;
use super::truth::{self, GroundTruth};
use super::view::Finish;
use super::{Distortion, RenderError};

/// Camera motion during the exposure, for motion blur.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Camera twist in the camera frame: (vx, vy, vz) m/s, (ωx, ωy, ωz) rad/s.
    pub twist: [f64; 6],
    /// Exposure time (s); the image integrates poses over
    /// [−exposure/2, +exposure/2] around the given pose.
    pub exposure_s: f64,
}

impl Motion {
    /// Sub-exposure poses the image integrates.
    pub const STEPS: usize = 8;

    /// A random hand-held or arm-driven shake: up to 0.12 m/s across the
    /// view and 0.05 m/s along it, 0.6 rad/s about the image axes and
    /// 0.3 rad/s about the optical axis, over an 8–20 ms exposure. The one
    /// sampler the test sets and the dataset generators share; its seven
    /// draws, in this order, are part of their recorded seeds.
    pub fn random(rng: &mut impl rand::Rng) -> Self {
        Self::random_exposure(rng, [0.008, 0.02])
    }

    /// [`Motion::random`] with the exposure time drawn from `exposure_s`.
    pub fn random_exposure(rng: &mut impl rand::Rng, exposure_s: [f64; 2]) -> Self {
        Self {
            twist: [
                rng.random_range(-0.12..0.12),
                rng.random_range(-0.12..0.12),
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.6..0.6),
                rng.random_range(-0.6..0.6),
                rng.random_range(-0.3..0.3),
            ],
            exposure_s: rng.random_range(exposure_s[0]..exposure_s[1]),
        }
    }

    /// The camera poses at the [`Motion::STEPS`] sub-exposure instants
    /// around `pose` (the mid-exposure pose).
    pub fn poses(&self, pose: &Isometry3<f64>) -> [Isometry3<f64>; Self::STEPS] {
        std::array::from_fn(|s| {
            let tau = ((s as f64 + 0.5) / Self::STEPS as f64 - 0.5) * self.exposure_s;
            let t = &self.twist;
            let delta = Isometry3::new(
                Vector3::new(t[0], t[1], t[2]) * tau,
                Vector3::new(t[3], t[4], t[5]) * tau,
            );
            pose * delta
        })
    }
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
    pub(super) model: CameraModel,
    /// Ray (x, y) through each pixel centre and the pixel's normalised
    /// squared radius (for vignetting).
    pub(super) centers: Vec<[f32; 3]>,
    /// Rays through pixel corners, (W+1) × (H+1), for supersampling.
    pub(super) corners: Vec<[f32; 2]>,
    /// World footprint per unit distance of one pixel, with a safety factor.
    pub(super) pix: f32,
    /// Normalised squared radius of each pixel centre (vignetting).
    pub(super) r2: Vec<f32>,
    /// The centre rays' x and y again, contiguous (for SIMD loads).
    pub(super) rx: Vec<f32>,
    pub(super) ry: Vec<f32>,
    /// Motion-blur accumulator, each row planar as `row`.
    pub(super) acc: Vec<f32>,
    /// One row of linear RGB, planar: W red values, W green, W blue.
    pub(super) row: Vec<f32>,
    pub(super) lut: Vec<u8>,
    /// The same table as 32-bit entries, for SIMD gathers.
    pub(super) lut32: Vec<i32>,
    /// Use the SIMD kernels where the CPU has them (default; tests compare
    /// against the scalar path).
    pub(super) simd: bool,
    /// One row scratch buffer per extra render thread (empty: render on
    /// the calling thread only).
    pub(super) spare_rows: Vec<Vec<f32>>,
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
        // Sub-exposure poses for motion blur, computed once per frame so
        // every band integrates exactly the same ones.
        let blur = opts.motion.map(|m| m.poses(pose));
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
            rays: Rays {
                rx: &self.rx,
                ry: &self.ry,
                centers: &self.centers,
                corners: &self.corners,
                pix: self.pix,
                k,
            },
            r2: &self.r2,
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
