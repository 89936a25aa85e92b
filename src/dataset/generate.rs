//! `ibvsd dataset generate`: the paper's data collection, in simulation.
//!
//! The paper records the wrist camera while the arm moves at random above
//! the tea bag. Here the simulated arm does the same: each *trajectory* is a
//! random walk of `traj_len` joint configurations (within the configured
//! joint limits) from which the whole tea bag is in view; the camera pose
//! comes from forward kinematics (`Config::arm`), exactly as in the daemon's
//! sim camera, and every frame is rendered by `ibvs_sim`'s renderer with
//! its exact ground truth.
//!
//! What varies, and where:
//! - per trajectory: the start configuration (a quarter of them steep,
//!   35–60° from vertical, the rest 0–35°), and the bag's pose on the table,
//!   placed where the start camera looks (a trajectory is one physical
//!   set-up, so the arm's motion is what moves the bag in the image);
//! - per scene, a new one every `scene_every` frames of a trajectory
//!   (default 5): table material and texture, bag size and appearance,
//!   lighting, distractors, sensor — drawn with `SceneParams::random` from
//!   one of the *conditions* below, which mirror the frozen test set's
//!   subsets (sim/src/render/testset.rs) so that the training data covers
//!   what the model is tested on: `clean`, `mixed` (the default ranges),
//!   `low_light`, `shadow_corner` (a cast shadow over one corner) and
//!   `distractors` (clutter); one scene in ten is JPEG-compressed like a UVC
//!   camera's MJPEG. Compiling a scene (its procedural textures) costs
//!   ~85 ms against ~5 ms per rendered frame, which is why scenes are
//!   shared by a few frames: `--scene-every 1` gives every frame its own;
//! - per frame: the pose, the sensor noise, and with probability 0.15 motion
//!   blur (a random camera twist during the exposure, as in the test set's
//!   `motion_blur` subset).
//!
//! Reproducible: trajectory `t` draws from ChaCha8 stream `t` of the master
//! seed, so the bytes do not depend on the thread count or the order in
//! which threads finish.

use std::path::Path;

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::DatasetError;
use super::format::{self, FORMAT_VERSION, FrameRow, FramesTable, LabelRow, Meta, image_name};
use crate::config::{Config, to_isometry};
use crate::kinematics::{Arm, JointLimits, OMX_JOINTS};
use ibvs_sim::render::{
    CameraModel, Distortion, FrameOptions, GroundTruth, Intrinsics, Motion, PhotoBank, PhotoMix,
    RENDERER_VERSION, Ranges, Renderer, Scene, SceneParams, Shadow,
};

/// The scene conditions scenes are drawn from, with their weights.
pub const CONDITIONS: [(&str, f64); 5] = [
    ("clean", 0.2),
    ("mixed", 0.3),
    ("low_light", 0.17),
    ("shadow_corner", 0.17),
    ("distractors", 0.16),
];
/// Probability that a frame has motion blur.
pub const BLUR_PROBABILITY: f64 = 0.15;

/// Extra columns `generate` writes to frames.csv (after `source`).
pub const EXTRA_COLUMNS: [&str; 20] = [
    "augment",
    "condition",
    "bag_x",
    "bag_y",
    "bag_yaw",
    "bag_length",
    "bag_width",
    "tilt_deg",
    "blur",
    "jpeg",
    "visible1",
    "visible2",
    "visible3",
    "visible4",
    "depth1",
    "depth2",
    "depth3",
    "depth4",
    "in_image",
    "frame_index",
];

/// Largest bag any condition draws (Ranges: 0.060–0.075 × 0.050–0.060 m):
/// a pose that shows this rectangle whole shows every drawn bag whole.
const MAX_BAG: [f64; 2] = [0.075, 0.060];
/// Highest camera above the table (m).
const MAX_HEIGHT: f64 = 0.45;
/// Camera–bag distance range along the viewing ray (m).
const DISTANCE: [f64; 2] = [0.10, 0.40];
/// Bag centres closer than this to the base axis would lie under the robot.
const MIN_REACH: f64 = 0.12;
/// Optical-axis tilt from vertical (rad): steep start poses, others, and
/// the most a walk may reach.
const STEEP_TILT: [f64; 2] = [0.61, 1.05];
const NORMAL_TILT: [f64; 2] = [0.0, 0.61];
const MAX_TILT: f64 = 1.08;
/// Fraction of trajectories that start steep.
const STEEP_FRACTION: f64 = 0.25;
/// Random-walk step σ per joint (rad).
const STEP_SIGMA: [f64; 4] = [0.05, 0.04, 0.04, 0.06];
/// Probability that a frame is JPEG-compressed.
const JPEG_PROBABILITY: f64 = 0.1;

/// What to generate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GenerateOptions {
    /// Number of images.
    pub count: usize,
    /// Master seed.
    pub seed: u64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Frames per trajectory.
    pub traj_len: usize,
    /// A new scene every this many frames of a trajectory.
    pub scene_every: usize,
    /// Worker threads (0: all cores).
    #[serde(skip)]
    pub threads: usize,
    /// Where the config came from (recorded in meta.json).
    pub config_name: String,
    /// A photo bank folder (`ibvs_sim::render::PhotoBank`): real
    /// photographs on tables and distractors at `PhotoMix::default` rates.
    pub photos: Option<std::path::PathBuf>,
}

impl Default for GenerateOptions {
    fn default() -> Self {
        Self {
            count: 1000,
            seed: 0,
            width: 320,
            height: 180,
            traj_len: 10,
            scene_every: 5,
            threads: 0,
            config_name: crate::config::EMBEDDED_SIM_NAME.into(),
            photos: None,
        }
    }
}

/// What `generate` did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GenerateSummary {
    /// Images written.
    pub images: usize,
    /// Trajectories.
    pub trajectories: usize,
    /// Frames per condition.
    pub conditions: std::collections::BTreeMap<String, usize>,
    /// Frames whose camera was steeper than 35°.
    pub steep: usize,
    /// Wall time (s).
    pub seconds: f64,
}

/// One planned frame: where the camera is and what it sees.
#[derive(Debug, Clone, PartialEq)]
pub struct FramePlan {
    /// Global image index.
    pub index: usize,
    /// Trajectory id.
    pub trajectory: usize,
    /// Joint angles.
    pub q: [f64; 4],
    /// Camera pose in the world.
    pub pose: Isometry3<f64>,
    /// Index of its scene in [`TrajectoryPlan::scenes`].
    pub scene: usize,
    /// Render options (motion blur, noise index).
    pub options: FrameOptions,
    /// Optical-axis tilt from vertical (rad).
    pub tilt: f64,
}

/// A scene of a trajectory and the condition it was drawn from.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenePlan {
    /// The scene.
    pub params: SceneParams,
    /// Condition name (one of [`CONDITIONS`]).
    pub condition: &'static str,
}

/// One trajectory: its scenes and its frames.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryPlan {
    /// Scenes, in order of first use.
    pub scenes: Vec<ScenePlan>,
    /// Frames.
    pub frames: Vec<FramePlan>,
}

/// Plans trajectories and renders frames; one per worker thread.
#[derive(Debug, Clone)]
pub struct Generator {
    arm: Arm<OMX_JOINTS>,
    limits: JointLimits<OMX_JOINTS>,
    model: CameraModel,
    min_height: f64,
    opts: GenerateOptions,
    /// Loaded from `opts.photos`; shared by the worker threads.
    photos: Option<std::sync::Arc<PhotoBank>>,
}

/// Lens distortion of the config as the renderer's (k1, k2, p1, p2, k3).
fn distortion_of(config: &Config) -> Result<Distortion, DatasetError> {
    match config.camera.intrinsics.distortion.as_deref() {
        None => Ok(Distortion::default()),
        Some(d) if d.len() == 4 || d.len() == 5 => Ok(Distortion::from_opencv(d)),
        Some(d) => Err(DatasetError::Argument {
            arg: "--config",
            reason: format!(
                "camera.intrinsics.distortion has {} values; the renderer models only k1, k2, p1, p2, k3",
                d.len()
            ),
        }),
    }
}

fn tilt_of(pose: &Isometry3<f64>) -> f64 {
    let z = pose.rotation * Vector3::z();
    (-z.z).clamp(-1.0, 1.0).acos()
}

/// Corners of a `size` rectangle at `center`/`yaw` on the table.
fn rect_world(center: [f64; 2], yaw: f64, size: [f64; 2]) -> [[f64; 3]; 4] {
    let (s, c) = yaw.sin_cos();
    let (hl, hw) = (size[0] / 2.0, size[1] / 2.0);
    [[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]]
        .map(|[x, y]| [center[0] + c * x - s * y, center[1] + s * x + c * y, 0.0])
}

impl Generator {
    /// A generator for `config`'s arm and camera at the options' size.
    pub fn new(config: &Config, opts: &GenerateOptions) -> Result<Self, DatasetError> {
        if opts.count == 0 {
            return Err(DatasetError::Argument {
                arg: "--count",
                reason: "must be at least 1".into(),
            });
        }
        if opts.scene_every == 0 {
            return Err(DatasetError::Argument {
                arg: "--scene-every",
                reason: "must be at least 1".into(),
            });
        }
        if opts.traj_len == 0 {
            return Err(DatasetError::Argument {
                arg: "--traj-len",
                reason: "must be at least 1".into(),
            });
        }
        if !(16..=4096).contains(&opts.width) || !(16..=4096).contains(&opts.height) {
            return Err(DatasetError::Argument {
                arg: "--size",
                reason: format!(
                    "{}x{}: each side must be 16..4096 px",
                    opts.width, opts.height
                ),
            });
        }
        let intrinsics = config
            .camera
            .intrinsics
            .scaled_to(opts.width, opts.height)
            .pinhole();
        let model = CameraModel {
            intrinsics,
            distortion: distortion_of(config)?,
        };
        // Validate the camera once here (the workers' renderers are then
        // known to build).
        Renderer::new(intrinsics, model.distortion)?;
        let photos = match &opts.photos {
            None => None,
            Some(dir) => Some(std::sync::Arc::new(PhotoBank::load(dir).map_err(|e| {
                DatasetError::Argument {
                    arg: "--photos",
                    reason: e.to_string(),
                }
            })?)),
        };
        Ok(Self {
            photos,
            arm: config.arm()?,
            limits: config.joint_limits()?,
            model,
            min_height: config.safety.min_camera_height_m.max(0.06),
            opts: opts.clone(),
        })
    }

    /// The intrinsics images are rendered with.
    pub fn intrinsics(&self) -> Intrinsics {
        self.model.intrinsics
    }

    /// The lens distortion images are rendered with.
    pub fn distortion(&self) -> Distortion {
        self.model.distortion
    }

    /// Number of trajectories for the options' count.
    pub fn trajectories(&self) -> usize {
        self.opts.count.div_ceil(self.opts.traj_len)
    }

    fn camera(&self, q: &[f64; 4]) -> Isometry3<f64> {
        to_isometry(&self.arm.camera_pose(q))
    }

    /// All four points strictly inside the image with a margin of 1 % of
    /// the width.
    fn shows(&self, pose: &Isometry3<f64>, world: &[[f64; 3]; 4]) -> bool {
        let k = &self.model.intrinsics;
        let m = 0.01 * f64::from(k.width);
        let inv = pose.inverse();
        world.iter().all(|p| {
            let pc = inv * Point3::from(*p);
            match self.model.project(&pc.coords) {
                Some([u, v]) => {
                    u >= m && u <= f64::from(k.width) - m && v >= m && v <= f64::from(k.height) - m
                }
                None => false,
            }
        })
    }

    /// A camera pose the walk may visit: above the table, not looking up.
    fn pose_ok(&self, pose: &Isometry3<f64>) -> bool {
        let h = pose.translation.vector.z;
        h >= self.min_height && h <= MAX_HEIGHT && tilt_of(pose) <= MAX_TILT
    }

    fn uniform_q(&self, rng: &mut ChaCha8Rng) -> [f64; 4] {
        let (lo, hi) = (self.limits.lower(), self.limits.upper());
        std::array::from_fn(|i| {
            // The base joint: in front of the robot (the table is the same
            // everywhere, so the half circle loses nothing).
            let (a, b) = if i == 0 {
                (
                    lo[0].max(-std::f64::consts::FRAC_PI_2),
                    hi[0].min(std::f64::consts::FRAC_PI_2),
                )
            } else {
                (lo[i], hi[i])
            };
            if b > a { rng.random_range(a..b) } else { a }
        })
    }

    /// Start configuration and bag pose of a trajectory.
    fn start(&self, rng: &mut ChaCha8Rng) -> ([f64; 4], [f64; 2], f64) {
        let band = if rng.random_bool(STEEP_FRACTION) {
            STEEP_TILT
        } else {
            NORMAL_TILT
        };
        let k = self.model.intrinsics;
        let (w, h) = (f64::from(k.width), f64::from(k.height));
        let mut best = None;
        for attempt in 0..200_000 {
            let q = self.uniform_q(rng);
            let pose = self.camera(&q);
            let tilt = tilt_of(&pose);
            // Fall back to any tilt after many tries (limits that cannot
            // reach the band must not hang the tool).
            let in_band = (band[0]..=band[1]).contains(&tilt) || attempt > 100_000;
            if !in_band || !self.pose_ok(&pose) {
                continue;
            }
            let u = rng.random_range(0.3 * w..0.7 * w);
            let v = rng.random_range(0.3 * h..0.7 * h);
            let ray = pose.rotation * self.model.pixel_ray(u, v);
            if ray.z >= -1e-6 {
                continue;
            }
            let t = -pose.translation.vector.z / ray.z;
            let dist = t * ray.norm();
            if !(DISTANCE[0]..=DISTANCE[1]).contains(&dist) {
                continue;
            }
            let hit = pose.translation.vector + ray * t;
            let center = [hit.x, hit.y];
            if center[0].hypot(center[1]) < MIN_REACH {
                continue;
            }
            let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            if self.shows(&pose, &rect_world(center, yaw, MAX_BAG)) {
                best = Some((q, center, yaw));
                break;
            }
        }
        // Unreachable for any arm that can look at the table; the default
        // keeps the tool total (the walk then stands still).
        best.unwrap_or(([0.0, 0.0, -0.4, 1.6], [0.27, 0.0], 0.0))
    }

    /// One random-walk step from `q` that keeps the bag in view (the pose
    /// itself when no step is found: the frame is then re-lit, not moved).
    fn step(&self, rng: &mut ChaCha8Rng, q: &[f64; 4], bag: &[[f64; 3]; 4]) -> [f64; 4] {
        let (lo, hi) = (self.limits.lower(), self.limits.upper());
        for attempt in 0..40 {
            let scale = 0.5f64.powi(attempt / 10);
            let next: [f64; 4] = std::array::from_fn(|i| {
                let g: f64 = gaussian(rng);
                (q[i] + g * STEP_SIGMA[i] * scale).clamp(lo[i], hi[i])
            });
            let pose = self.camera(&next);
            if self.pose_ok(&pose) && self.shows(&pose, bag) {
                return next;
            }
        }
        *q
    }

    /// The frames of trajectory `t` (deterministic in seed and `t`).
    pub fn plan(&self, t: usize) -> TrajectoryPlan {
        let mut rng = ChaCha8Rng::seed_from_u64(self.opts.seed);
        rng.set_stream(t as u64);
        let first = t * self.opts.traj_len;
        let n = self
            .opts
            .traj_len
            .min(self.opts.count.saturating_sub(first));
        let (mut q, center, yaw) = self.start(&mut rng);
        let bag_max = rect_world(center, yaw, MAX_BAG);
        let mut plan = TrajectoryPlan {
            scenes: Vec::new(),
            frames: Vec::with_capacity(n),
        };
        for k in 0..n {
            if k > 0 {
                q = self.step(&mut rng, &q, &bag_max);
            }
            if k % self.opts.scene_every == 0 {
                plan.scenes.push(self.scene(&mut rng, center, yaw));
            }
            let pose = self.camera(&q);
            let motion = rng
                .random_bool(BLUR_PROBABILITY)
                .then(|| Motion::random(&mut rng));
            plan.frames.push(FramePlan {
                index: first + k,
                trajectory: t,
                q,
                pose,
                scene: plan.scenes.len() - 1,
                options: FrameOptions {
                    frame_index: (first + k) as u64,
                    motion,
                },
                tilt: tilt_of(&pose),
            });
        }
        plan
    }

    fn scene(&self, rng: &mut ChaCha8Rng, center: [f64; 2], yaw: f64) -> ScenePlan {
        let seed: u64 = rng.random();
        let x: f64 = rng.random();
        let mut acc = 0.0;
        let mut condition = CONDITIONS[CONDITIONS.len() - 1].0;
        for (name, w) in CONDITIONS {
            acc += w;
            if x < acc {
                condition = name;
                break;
            }
        }
        let ranges = match condition {
            "clean" | "shadow_corner" => Ranges::clean(),
            "low_light" => Ranges::low_light(),
            "distractors" => Ranges::cluttered(),
            _ => Ranges::default(),
        };
        let mut scene = SceneParams::random(seed, &ranges);
        // Move the drawn bag (and what was placed relative to it) to the
        // trajectory's bag pose.
        let mut delta = [0.0; 2];
        if let Some(bag) = scene.bag_mut() {
            delta = [center[0] - bag.center[0], center[1] - bag.center[1]];
            bag.center = center;
            bag.yaw = yaw;
        }
        let shift = |p: &mut [f64; 2]| {
            p[0] += delta[0];
            p[1] += delta[1];
        };
        for d in &mut scene.distractors {
            shift(&mut d.center);
        }
        shift(&mut scene.lighting.hotspot);
        if let Some(s) = &mut scene.shadow {
            shift(&mut s.a);
            shift(&mut s.b);
        }
        if condition == "shadow_corner" {
            let corners = scene.bag().map(|b| b.corners_world()).unwrap_or_default();
            let c = corners[rng.random_range(0..4)];
            let s = Shadow::random_over_point([c[0], c[1]], rng);
            scene.shadow = Some(s);
        }
        if rng.random_bool(JPEG_PROBABILITY) {
            scene.sensor.jpeg_quality = Some(rng.random_range(55..=95));
        }
        if let Some(bank) = &self.photos {
            scene.add_photos(seed, &bank.names(), &PhotoMix::default());
        }
        ScenePlan {
            params: scene,
            condition,
        }
    }

    /// Render a planned frame of a compiled scene into `rgb` (W × H × 3).
    pub fn render(
        &self,
        renderer: &mut Renderer,
        scene: &Scene,
        frame: &FramePlan,
        rgb: &mut [u8],
    ) -> Result<GroundTruth, DatasetError> {
        Ok(renderer.render(scene, &frame.pose, &frame.options, rgb)?)
    }

    /// A renderer for this generator's camera.
    pub fn renderer(&self) -> Result<Renderer, DatasetError> {
        Ok(Renderer::new(self.model.intrinsics, self.model.distortion)?)
    }

    /// The labels.csv and frames.csv rows of a rendered frame.
    pub fn rows(
        &self,
        scene: &ScenePlan,
        plan: &FramePlan,
        gt: &GroundTruth,
    ) -> (LabelRow, FrameRow) {
        let k = self.model.intrinsics;
        let file = image_name(plan.index);
        let bag = scene.params.bag();
        let b = |f: fn(&ibvs_sim::render::BagParams) -> f64| bag.map(f).unwrap_or(f64::NAN);
        let mut extra = vec![
            "none".to_string(),
            scene.condition.to_string(),
            b(|b| b.center[0]).to_string(),
            b(|b| b.center[1]).to_string(),
            b(|b| b.yaw).to_string(),
            b(|b| b.length).to_string(),
            b(|b| b.width).to_string(),
            format!("{:.3}", plan.tilt.to_degrees()),
            u8::from(plan.options.motion.is_some()).to_string(),
            scene.params.sensor.jpeg_quality.unwrap_or(0).to_string(),
        ];
        extra.extend(gt.visible.iter().map(|v| u8::from(*v).to_string()));
        extra.extend(gt.depth.iter().map(|d| d.to_string()));
        extra.push(u8::from(gt.all_in_image()).to_string());
        extra.push(plan.options.frame_index.to_string());
        (
            LabelRow {
                file: file.clone(),
                corners: gt.relative(k.width, k.height),
            },
            FrameRow {
                file: file.clone(),
                trajectory: plan.trajectory as u64,
                q: plan.q,
                scene_seed: scene.params.seed,
                source: file,
                extra,
            },
        )
    }
}

impl Generator {
    /// Render trajectory `t` into `images_dir` with this thread's
    /// `renderer` and frame buffer `rgb`: its frames' rows, condition and
    /// tilt.
    fn trajectory(
        &self,
        renderer: &mut Renderer,
        rgb: &mut [u8],
        images_dir: &Path,
        t: usize,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<Vec<Finished>, DatasetError> {
        let mut rows = Vec::new();
        let plan = self.plan(t);
        // Frames of one scene are consecutive: compile each once.
        for (si, sp) in plan.scenes.iter().enumerate() {
            let scene = Scene::with_photos(&sp.params, self.photos.as_deref())?;
            for frame in plan.frames.iter().filter(|f| f.scene == si) {
                let gt = self.render(renderer, &scene, frame, rgb)?;
                let path = images_dir.join(format!("{:05}.png", frame.index));
                format::save_png(&path, self.opts.width, self.opts.height, rgb)?;
                let (l, f) = self.rows(sp, frame, &gt);
                rows.push((l, f, sp.condition, frame.tilt));
                progress(1);
            }
        }
        Ok(rows)
    }
}

/// A standard normal draw (Box–Muller; rand_distr is not a dependency).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A rendered frame's rows, condition and tilt.
type Finished = (LabelRow, FrameRow, &'static str, f64);

/// Generate a dataset into `out` (which must not hold one yet).
/// `progress` is called with the number of images finished since its last
/// call, from the worker threads.
pub fn generate(
    config: &Config,
    opts: &GenerateOptions,
    out: &Path,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<GenerateSummary, DatasetError> {
    let t0 = std::time::Instant::now();
    let generator = Generator::new(config, opts)?;
    let images_dir = format::create_dataset_dir(out)?;
    let n_traj = generator.trajectories();
    let (w, h) = (opts.width, opts.height);
    let results = crate::parallel::map_indexed(
        n_traj,
        opts.threads,
        || {
            Ok((
                generator.renderer()?,
                vec![0u8; 3 * w as usize * h as usize],
            ))
        },
        |(renderer, rgb), t| generator.trajectory(renderer, rgb, &images_dir, t, progress),
    )?;
    let mut labels = Vec::with_capacity(opts.count);
    let mut frames = FramesTable {
        extra_columns: EXTRA_COLUMNS.iter().map(|s| s.to_string()).collect(),
        rows: Vec::with_capacity(opts.count),
    };
    let mut conditions = std::collections::BTreeMap::new();
    let mut steep = 0;
    for rows in results {
        for (l, f, c, tilt) in rows {
            labels.push(l);
            frames.rows.push(f);
            *conditions.entry(c.to_string()).or_insert(0) += 1;
            steep += usize::from(tilt > NORMAL_TILT[1]);
        }
    }
    format::write_labels(&out.join(format::LABELS_CSV), &labels)?;
    format::write_frames(&out.join(format::FRAMES_CSV), &frames)?;
    let k = generator.intrinsics();
    let d = generator.distortion();
    let meta = Meta {
        format_version: FORMAT_VERSION,
        renderer_version: RENDERER_VERSION,
        source: "sim".into(),
        seed: opts.seed,
        count: labels.len(),
        size: [w, h],
        intrinsics: k,
        distortion: (!d.is_zero()).then_some(d.to_opencv()),
        generator: serde_json::json!({
            "tool": "ibvsd dataset generate",
            "ibvsd_version": env!("CARGO_PKG_VERSION"),
            "args": opts,
            "trajectories": n_traj,
            "conditions": CONDITIONS.iter().map(|(n, w)| serde_json::json!({"name": n, "weight": w})).collect::<Vec<_>>(),
            "steep_fraction": STEEP_FRACTION,
            "blur_probability": BLUR_PROBABILITY,
            "jpeg_probability": JPEG_PROBABILITY,
            "step_sigma_rad": STEP_SIGMA,
            "photo_bank": generator.photos.as_ref().map(|b| b.names()),
            "photo_mix": generator.photos.as_ref().map(|_| PhotoMix::default()),
        }),
        augmented: None,
    };
    format::write_meta(&out.join(format::META_JSON), &meta)?;
    Ok(GenerateSummary {
        images: labels.len(),
        trajectories: n_traj,
        conditions,
        steep,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
