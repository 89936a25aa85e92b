//! Scene description: everything that makes one image, drawn from a seed.
//!
//! All lengths are metres in the world (base) frame, the table is z = 0,
//! colours are linear RGB in [0, 1]. `SceneParams` is plain data (serde) so
//! a dataset can store the exact scene next to each image; `random` draws
//! one from `Ranges` with ChaCha8 so any image is reproducible from its seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Table surface material.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TableKind {
    /// Wood grain with growth rings and pores.
    Wood,
    /// Speckled office laminate.
    Laminate,
    /// Woven cloth (tablecloth, mat).
    Cloth,
    /// Plain painted surface with low-frequency blotches and fine noise.
    Plain,
    /// Wooden planks: grain along each plank, a dark seam between planks
    /// (`feature_scale` is the plank width). Renderer v4.
    Planks,
    /// Cloth stripes of the two colours (`feature_scale`: stripe period).
    /// Renderer v4.
    Stripes,
    /// Gingham check: the two colours' stripes crossed, their overlap
    /// darkest (`feature_scale`: check period). Renderer v4.
    Check,
    /// Stone or concrete: speckles, veins and pits (`feature_scale`: vein
    /// spacing). Renderer v4.
    Stone,
}

/// The table's procedural texture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableParams {
    /// Material.
    pub kind: TableKind,
    /// Main colour (linear RGB).
    pub color_a: [f32; 3],
    /// Secondary colour (grain, threads, speckles).
    pub color_b: [f32; 3],
    /// Characteristic feature size in metres (grain spacing, thread pitch).
    pub feature_scale: f64,
    /// Direction of grain/weave (rad, world frame).
    pub angle: f64,
    /// Strength of the fine noise, 0–1.
    pub roughness: f32,
    /// A photograph as the table top instead of the procedural material
    /// (`kind` and the colours are then unused). Needs a
    /// [`super::PhotoBank`] holding it (`Scene::with_photos`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub photo: Option<PhotoRef>,
}

/// A photograph of a [`super::PhotoBank`] used as a surface texture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhotoRef {
    /// File name in the bank.
    pub name: String,
    /// Size of the (square) photo on the table, metres.
    pub size_m: f64,
    /// Per-channel albedo scale (exposure and tint of the print or surface).
    pub tint: [f32; 3],
}

/// The tea bag (a paper pillow with a sealed border, string and tag).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BagParams {
    /// Centre on the table (m).
    pub center: [f64; 2],
    /// Rotation of the long side from world x (rad).
    pub yaw: f64,
    /// Long side (m).
    pub length: f64,
    /// Short side (m).
    pub width: f64,
    /// Corner rounding radius (m). Ground-truth corners are those of the
    /// unrounded rectangle (where the edge lines meet).
    pub corner_radius: f64,
    /// Width of the crimped seal border (m).
    pub seal_width: f64,
    /// Paper colour.
    pub paper: [f32; 3],
    /// Colour of the tea seen through the paper.
    pub tea: [f32; 3],
    /// How much tea shows through (0–1).
    pub tea_amount: f32,
    /// Printed label on the bag, if any: ink colour.
    pub label: Option<[f32; 3]>,
    /// String and tag, if any.
    pub tag: Option<TagParams>,
}

/// The paper tag on the end of the string.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TagParams {
    /// Tag centre in the bag frame (m): beyond the +x short side.
    pub offset: [f64; 2],
    /// Tag rotation relative to the bag (rad).
    pub yaw: f64,
    /// Tag size (m).
    pub size: [f64; 2],
    /// Card colour.
    pub color: [f32; 3],
    /// Print colour.
    pub ink: [f32; 3],
    /// Sideways bow of the string (m).
    pub string_bow: f64,
}

/// Four tag36h11 tags at the corners of a square (AprilTag variant).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AprilTagParams {
    /// Centre of the square (m).
    pub center: [f64; 2],
    /// Rotation (rad).
    pub yaw: f64,
    /// Distance between neighbouring tag centres (m).
    pub spacing: f64,
    /// Tag size measured across the black border (8 of the 10 cells), m.
    pub tag_size: f64,
    /// tag36h11 ids at the square's corners, counter-clockwise from (−,−).
    pub ids: [u32; 4],
}

/// What the camera is meant to find.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// The tea bag (the paper's target).
    TeaBag(BagParams),
    /// Four AprilTags on a white sheet (for the tag detector).
    AprilTags(AprilTagParams),
}

/// Illumination and exposure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lighting {
    /// Ambient (sky/room) irradiance.
    pub ambient: f32,
    /// Directional (lamp/window) irradiance; the cast shadow removes it.
    pub directional: f32,
    /// Direction the light comes from, azimuth (rad, world).
    pub azimuth: f64,
    /// Colour temperature of the light (K); the camera's white balance is
    /// fixed at 5500 K so other values tint the image.
    pub color_temp_k: f32,
    /// Centre of a broad lamp hotspot on the table (m).
    pub hotspot: [f64; 2],
    /// Hotspot radius (m).
    pub hotspot_radius: f64,
    /// Extra gain at the hotspot centre.
    pub hotspot_gain: f32,
    /// Lens vignetting: relative fall-off at the image corner.
    pub vignetting: f32,
    /// Exposure gain (1 = well exposed).
    pub exposure: f32,
}

/// Shadow of an off-screen occluder (e.g. the arm) cast on the table: a
/// capsule from `a` to `b` with a soft edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shadow {
    /// One end (m).
    pub a: [f64; 2],
    /// Other end (m), usually far outside the view.
    pub b: [f64; 2],
    /// Half width (m).
    pub half_width: f64,
    /// Penumbra half-width (m).
    pub penumbra: f64,
    /// Fraction of the directional light blocked (0–1).
    pub strength: f32,
}

impl Shadow {
    /// A shadow whose rounded end covers `point` (e.g. a bag corner), with
    /// the occluder coming in from direction `from_angle`.
    pub fn over_point(point: [f64; 2], from_angle: f64, half_width: f64, penumbra: f64) -> Self {
        let (s, c) = from_angle.sin_cos();
        let reach = half_width * 0.5;
        Self {
            a: [point[0] - c * reach, point[1] - s * reach],
            b: [point[0] + c * 0.6, point[1] + s * 0.6],
            half_width,
            penumbra,
            strength: 0.9,
        }
    }

    /// The "shadow_corner" condition's hard shadow over `point`: direction,
    /// width, penumbra and strength drawn from `rng`, in that order (the
    /// data generator and the test sets draw the same).
    pub fn random_over_point(point: [f64; 2], rng: &mut impl Rng) -> Self {
        let mut s = Self::over_point(
            point,
            rng.random_range(0.0..std::f64::consts::TAU),
            rng.random_range(0.012..0.03),
            rng.random_range(0.0015..0.008),
        );
        s.strength = rng.random_range(0.75..1.0);
        s
    }
}

/// Shape of a distractor object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistractorShape {
    /// Rounded rectangle (card, sticky note, phone, coaster).
    Rect {
        /// Half sizes (m).
        half: [f64; 2],
        /// Corner radius (m).
        radius: f64,
    },
    /// Disc (coin, cup coaster, lid).
    Disc {
        /// Radius (m).
        radius: f64,
    },
    /// Pen or pencil: a capsule.
    Pen {
        /// Half length (m).
        half_length: f64,
        /// Radius (m).
        radius: f64,
    },
}

/// Surface pattern of a distractor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    /// One colour with mottling.
    Solid,
    /// Stripes of the two colours.
    Stripes,
    /// Printed: text-like lines of the second colour.
    Print,
    /// A cup seen from above (on a disc): a light rim around a dark drink.
    /// Renderer v4.
    Cup,
}

/// Another object on the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distractor {
    /// Shape and size.
    pub shape: DistractorShape,
    /// Centre (m).
    pub center: [f64; 2],
    /// Rotation (rad).
    pub yaw: f64,
    /// Main colour.
    pub color: [f32; 3],
    /// Second colour.
    pub color2: [f32; 3],
    /// Pattern.
    pub pattern: Pattern,
    /// Lies on top of the target (can occlude corners) or under it.
    pub above_target: bool,
    /// A photograph printed over the whole object (a magazine, a photo
    /// print, a phone screen) instead of `pattern`; `size_m` is unused (the
    /// photo spans the object).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub photo: Option<PhotoRef>,
}

/// How often [`SceneParams::add_photos`] uses photographs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhotoMix {
    /// Probability that the table top is a photo.
    pub table: f64,
    /// Probability that each distractor is printed with a photo.
    pub distractor: f64,
    /// Most extra photo prints laid around the target (uniform 0..=extra).
    pub extra: u32,
    /// Probability that an extra print lies over the target's level (it can
    /// then cover a corner).
    pub extra_above: f64,
}

impl Default for PhotoMix {
    /// Half the tables, half the distractors, up to two prints, a fifth of
    /// them able to cover the target.
    fn default() -> Self {
        Self {
            table: 0.5,
            distractor: 0.5,
            extra: 2,
            extra_above: 0.2,
        }
    }
}

/// Sensor noise (linear units, 1 = full scale).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensor {
    /// Signal-independent read noise σ.
    pub read_noise: f32,
    /// Shot noise: σ = shot_noise · sqrt(signal).
    pub shot_noise: f32,
    /// Optional JPEG-like 8×8 DCT quantisation of luma (quality 1–100).
    pub jpeg_quality: Option<u8>,
}

/// Everything that defines one scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneParams {
    /// Seed the scene was drawn from (also seeds texture noise).
    pub seed: u64,
    /// Table.
    pub table: TableParams,
    /// Target.
    pub target: Target,
    /// Lighting.
    pub lighting: Lighting,
    /// Cast shadow, if any.
    pub shadow: Option<Shadow>,
    /// Other objects.
    pub distractors: Vec<Distractor>,
    /// Sensor.
    pub sensor: Sensor,
    /// Renderer-v4 appearance ([`SceneParams::apply_look`]); absent in
    /// v3 scenes, which then render exactly as before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub look: Option<super::look::Look>,
}

/// Ranges `SceneParams::random` draws from (uniform within each [lo, hi]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ranges {
    /// Bag long side (m).
    pub bag_length: [f64; 2],
    /// Bag short side (m).
    pub bag_width: [f64; 2],
    /// Bag centre x (m).
    pub bag_x: [f64; 2],
    /// Bag centre y (m).
    pub bag_y: [f64; 2],
    /// Bag yaw (rad).
    pub bag_yaw: [f64; 2],
    /// Ambient irradiance.
    pub ambient: [f32; 2],
    /// Directional irradiance.
    pub directional: [f32; 2],
    /// Exposure gain.
    pub exposure: [f32; 2],
    /// Colour temperature (K).
    pub color_temp_k: [f32; 2],
    /// Vignetting.
    pub vignetting: [f32; 2],
    /// Read noise σ.
    pub read_noise: [f32; 2],
    /// Shot noise factor.
    pub shot_noise: [f32; 2],
    /// Number of distractors (inclusive).
    pub distractors: [u32; 2],
    /// Probability of a cast shadow somewhere in the scene.
    pub shadow_probability: f64,
    /// Probability that the bag has a string and tag.
    pub tag_probability: f64,
    /// Probability of a printed label on the bag.
    pub label_probability: f64,
    /// Table materials to choose from.
    pub tables: Vec<TableKind>,
}

impl Default for Ranges {
    /// The general mix: realistic sizes and lighting, a few distractors.
    fn default() -> Self {
        Self {
            bag_length: [0.060, 0.075],
            bag_width: [0.050, 0.060],
            bag_x: [0.24, 0.30],
            bag_y: [-0.04, 0.04],
            bag_yaw: [-std::f64::consts::PI, std::f64::consts::PI],
            ambient: [0.35, 0.6],
            directional: [0.3, 0.6],
            exposure: [0.85, 1.15],
            color_temp_k: [3200.0, 6500.0],
            vignetting: [0.1, 0.35],
            read_noise: [0.002, 0.006],
            shot_noise: [0.004, 0.012],
            distractors: [0, 2],
            shadow_probability: 0.2,
            tag_probability: 0.7,
            label_probability: 0.5,
            tables: vec![
                TableKind::Wood,
                TableKind::Laminate,
                TableKind::Cloth,
                TableKind::Plain,
            ],
        }
    }
}

impl Ranges {
    /// Good light, no shadow, no distractors.
    pub fn clean() -> Self {
        Self {
            distractors: [0, 0],
            shadow_probability: 0.0,
            read_noise: [0.0015, 0.003],
            ..Self::default()
        }
    }

    /// Dim light and a high-gain sensor: dark, noisy images.
    pub fn low_light() -> Self {
        Self {
            exposure: [0.18, 0.4],
            read_noise: [0.008, 0.018],
            shot_noise: [0.012, 0.025],
            color_temp_k: [2700.0, 4000.0],
            vignetting: [0.3, 0.5],
            ..Self::default()
        }
    }

    /// Clutter: several distractors around (and over) the bag.
    pub fn cluttered() -> Self {
        Self {
            distractors: [3, 6],
            ..Self::default()
        }
    }
}

fn uf(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

fn uf32(rng: &mut ChaCha8Rng, r: [f32; 2]) -> f32 {
    uf(rng, [f64::from(r[0]), f64::from(r[1])]) as f32
}

fn mix3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn jitter(rng: &mut ChaCha8Rng, c: [f32; 3], amount: f32) -> [f32; 3] {
    let s = 1.0 + rng.random_range(-amount..amount);
    c.map(|v| (v * s * (1.0 + rng.random_range(-amount..amount) * 0.5)).clamp(0.0, 1.0))
}

/// A random saturated-ish object colour (linear RGB).
fn object_color(rng: &mut ChaCha8Rng) -> [f32; 3] {
    const PALETTE: [[f32; 3]; 10] = [
        [0.70, 0.05, 0.04], // red
        [0.03, 0.12, 0.45], // blue
        [0.05, 0.30, 0.08], // green
        [0.80, 0.55, 0.02], // yellow
        [0.02, 0.02, 0.02], // black
        [0.75, 0.75, 0.72], // white-ish
        [0.30, 0.30, 0.32], // grey
        [0.55, 0.20, 0.45], // purple
        [0.85, 0.30, 0.05], // orange
        [0.10, 0.35, 0.40], // teal
    ];
    let c = PALETTE[rng.random_range(0..PALETTE.len())];
    jitter(rng, c, 0.15)
}

fn table_params(rng: &mut ChaCha8Rng, kinds: &[TableKind]) -> TableParams {
    let kind = if kinds.is_empty() {
        TableKind::Plain
    } else {
        kinds[rng.random_range(0..kinds.len())]
    };
    let angle = rng.random_range(0.0..std::f64::consts::PI);
    let (a, b, scale, rough) = match kind {
        TableKind::Wood => {
            // Light oak to dark walnut.
            let t = rng.random_range(0.0..1.0f32);
            let a = mix3([0.55, 0.33, 0.15], [0.16, 0.07, 0.03], t);
            let b = a.map(|v| v * rng.random_range(0.55..0.75));
            (a, b, rng.random_range(0.004..0.012), 0.4)
        }
        TableKind::Laminate => {
            let g = rng.random_range(0.35..0.8f32);
            let a = jitter(rng, [g, g * 0.98, g * 0.94], 0.05);
            let b = a.map(|v| v * rng.random_range(0.4..0.7));
            (a, b, rng.random_range(0.0006..0.0015), 0.3)
        }
        TableKind::Cloth => {
            let a = object_color(rng).map(|v| v * 0.6 + 0.08);
            let b = a.map(|v| (v * 1.3).min(1.0));
            (a, b, rng.random_range(0.0025..0.005), 0.5)
        }
        // Renderer v4's kinds take their colours from a look
        // (`SceneParams::apply_look`); drawn here they are painted like Plain.
        TableKind::Plain
        | TableKind::Planks
        | TableKind::Stripes
        | TableKind::Check
        | TableKind::Stone => {
            let g = rng.random_range(0.05..0.6f32);
            let a = jitter(rng, [g, g, g * 0.97], 0.12);
            let b = a.map(|v| v * 0.85);
            (
                a,
                b,
                rng.random_range(0.02..0.08),
                rng.random_range(0.1..0.6),
            )
        }
    };
    TableParams {
        kind,
        color_a: a,
        color_b: b,
        feature_scale: scale,
        angle,
        roughness: rough,
        photo: None,
    }
}

fn distractor(rng: &mut ChaCha8Rng, bag_center: [f64; 2]) -> Distractor {
    let shape = match rng.random_range(0..3) {
        0 => DistractorShape::Rect {
            half: [rng.random_range(0.015..0.05), rng.random_range(0.012..0.04)],
            radius: rng.random_range(0.0..0.006),
        },
        1 => DistractorShape::Disc {
            radius: rng.random_range(0.008..0.04),
        },
        _ => DistractorShape::Pen {
            half_length: rng.random_range(0.05..0.08),
            radius: rng.random_range(0.003..0.006),
        },
    };
    let dist = rng.random_range(0.035..0.14);
    let ang = rng.random_range(0.0..std::f64::consts::TAU);
    let patterns = [Pattern::Solid, Pattern::Stripes, Pattern::Print];
    Distractor {
        shape,
        center: [
            bag_center[0] + dist * ang.cos(),
            bag_center[1] + dist * ang.sin(),
        ],
        yaw: rng.random_range(0.0..std::f64::consts::TAU),
        color: object_color(rng),
        color2: object_color(rng),
        pattern: patterns[rng.random_range(0..3)],
        above_target: rng.random_bool(0.3),
        photo: None,
    }
}

impl SceneParams {
    /// The daemon's default scene (DESIGN.md): bag 0.065 × 0.05 m centred
    /// at (0.27, 0, 0), long side along world x, on a light wooden table,
    /// good light, no distractors or shadow.
    pub fn default_scene() -> Self {
        let mut p = Self::random(0, &Ranges::clean());
        p.table = TableParams {
            kind: TableKind::Wood,
            color_a: [0.50, 0.31, 0.15],
            color_b: [0.32, 0.19, 0.08],
            feature_scale: 0.007,
            angle: 0.3,
            roughness: 0.4,
            photo: None,
        };
        p.lighting = Lighting {
            ambient: 0.5,
            directional: 0.45,
            azimuth: 2.4,
            color_temp_k: 5000.0,
            hotspot: [0.3, 0.05],
            hotspot_radius: 0.25,
            hotspot_gain: 0.15,
            vignetting: 0.2,
            exposure: 1.0,
        };
        p.sensor = Sensor {
            read_noise: 0.004,
            shot_noise: 0.008,
            jpeg_quality: None,
        };
        if let Target::TeaBag(b) = &mut p.target {
            b.center = [0.27, 0.0];
            b.yaw = 0.0;
            b.length = 0.065;
            b.width = 0.05;
        }
        p
    }

    /// Draw a scene from `seed` within `ranges`. Fields are public: override
    /// any of them afterwards (e.g. the bag pose).
    pub fn random(seed: u64, ranges: &Ranges) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let table = table_params(&mut rng, &ranges.tables);
        let length = uf(&mut rng, ranges.bag_length);
        let width = uf(&mut rng, ranges.bag_width);
        let center = [uf(&mut rng, ranges.bag_x), uf(&mut rng, ranges.bag_y)];
        let yaw = uf(&mut rng, ranges.bag_yaw);
        let paper = jitter(&mut rng, [0.80, 0.77, 0.68], 0.06);
        let tea = jitter(&mut rng, [0.22, 0.11, 0.04], 0.25);
        let tag = rng.random_bool(ranges.tag_probability).then(|| {
            let size = [
                rng.random_range(0.018..0.024),
                rng.random_range(0.022..0.03),
            ];
            let reach = rng.random_range(0.02..0.06);
            TagParams {
                offset: [
                    length / 2.0 + reach + size[1] / 2.0,
                    rng.random_range(-0.02..0.02),
                ],
                yaw: rng.random_range(-0.8..0.8),
                size,
                color: jitter(&mut rng, [0.8, 0.78, 0.72], 0.05),
                ink: object_color(&mut rng),
                string_bow: rng.random_range(-0.012..0.012),
            }
        });
        let label = rng
            .random_bool(ranges.label_probability)
            .then(|| object_color(&mut rng));
        let bag = BagParams {
            center,
            yaw,
            length,
            width,
            corner_radius: rng.random_range(0.0015..0.004),
            seal_width: rng.random_range(0.003..0.006),
            paper,
            tea,
            tea_amount: rng.random_range(0.25..0.6),
            label,
            tag,
        };
        let lighting = Lighting {
            ambient: uf32(&mut rng, ranges.ambient),
            directional: uf32(&mut rng, ranges.directional),
            azimuth: rng.random_range(0.0..std::f64::consts::TAU),
            color_temp_k: uf32(&mut rng, ranges.color_temp_k),
            hotspot: [
                center[0] + rng.random_range(-0.15..0.15),
                center[1] + rng.random_range(-0.15..0.15),
            ],
            hotspot_radius: rng.random_range(0.08..0.3),
            hotspot_gain: rng.random_range(0.0..0.35),
            vignetting: uf32(&mut rng, ranges.vignetting),
            exposure: uf32(&mut rng, ranges.exposure),
        };
        let shadow = rng.random_bool(ranges.shadow_probability).then(|| {
            let p = [
                center[0] + rng.random_range(-0.08..0.08),
                center[1] + rng.random_range(-0.08..0.08),
            ];
            let mut s = Shadow::over_point(
                p,
                rng.random_range(0.0..std::f64::consts::TAU),
                rng.random_range(0.015..0.035),
                rng.random_range(0.002..0.01),
            );
            s.strength = rng.random_range(0.7..1.0);
            s
        });
        let n = rng
            .random_range(ranges.distractors[0]..=ranges.distractors[1].max(ranges.distractors[0]));
        let distractors = (0..n).map(|_| distractor(&mut rng, center)).collect();
        let sensor = Sensor {
            read_noise: uf32(&mut rng, ranges.read_noise),
            shot_noise: uf32(&mut rng, ranges.shot_noise),
            jpeg_quality: None,
        };
        Self {
            seed,
            table,
            target: Target::TeaBag(bag),
            lighting,
            shadow,
            distractors,
            sensor,
            look: None,
        }
    }

    /// Put photographs from a bank (`names`, sorted as
    /// [`super::PhotoBank::names`] gives them) into this scene, drawn from
    /// `seed` with its own random stream (so the scene drawn by
    /// [`SceneParams::random`] is otherwise unchanged): with probability
    /// `mix.table` the table top becomes a photo; each distractor is
    /// printed with one with probability `mix.distractor`; and up to
    /// `mix.extra` more photo prints are laid around the target. Without
    /// names, nothing changes.
    pub fn add_photos(&mut self, seed: u64, names: &[&str], mix: &PhotoMix) {
        if names.is_empty() {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9407_0B4A_2C11_D00D);
        let pick = |rng: &mut ChaCha8Rng, size_m: f64| {
            // Exposure and a mild tint: the same photo printed, lit or
            // screened differently.
            let g = rng.random_range(0.35..1.0_f32);
            PhotoRef {
                name: names[rng.random_range(0..names.len())].to_owned(),
                size_m,
                tint: std::array::from_fn(|_| g * rng.random_range(0.85..1.15_f32)),
            }
        };
        if rng.random_bool(mix.table) {
            let size = rng.random_range(0.2..0.9);
            self.table.photo = Some(pick(&mut rng, size));
        }
        for d in &mut self.distractors {
            if rng.random_bool(mix.distractor) {
                d.photo = Some(pick(&mut rng, 0.0));
            }
        }
        let Some(center) = self.bag().map(|b| b.center) else {
            return;
        };
        for _ in 0..rng.random_range(0..=mix.extra) {
            let half: [f64; 2] = [rng.random_range(0.02..0.09), rng.random_range(0.015..0.07)];
            // Outside the bag's circumcircle by its half-diagonal at least:
            // prints lie beside the bag, or partly over it when above.
            let dist = rng.random_range(0.045..0.16) + 0.5 * half[0].min(half[1]);
            let ang = rng.random_range(0.0..std::f64::consts::TAU);
            let photo = pick(&mut rng, 0.0);
            self.distractors.push(Distractor {
                shape: DistractorShape::Rect {
                    half,
                    radius: rng.random_range(0.0..0.004),
                },
                center: [center[0] + dist * ang.cos(), center[1] + dist * ang.sin()],
                yaw: rng.random_range(0.0..std::f64::consts::TAU),
                color: [0.5; 3],
                color2: [0.5; 3],
                pattern: Pattern::Solid,
                above_target: rng.random_bool(mix.extra_above),
                photo: Some(photo),
            });
        }
    }

    /// Replace the target by four AprilTags centred where the bag was.
    pub fn with_apriltags(mut self, spacing: f64, tag_size: f64) -> Self {
        let (center, yaw) = match &self.target {
            Target::TeaBag(b) => (b.center, b.yaw),
            Target::AprilTags(t) => (t.center, t.yaw),
        };
        self.target = Target::AprilTags(AprilTagParams {
            center,
            yaw,
            spacing,
            tag_size,
            ids: [0, 1, 2, 3],
        });
        self
    }

    /// The bag, if the target is one.
    pub fn bag(&self) -> Option<&BagParams> {
        match &self.target {
            Target::TeaBag(b) => Some(b),
            Target::AprilTags(_) => None,
        }
    }

    /// The four ground-truth points of the target in the world: the bag's
    /// corners ([`BagParams::corners_world`]) lifted to the height of its
    /// paper there when a v4 look gives it a 3-D shape, or the AprilTag
    /// centres.
    pub fn truth_points(&self) -> [[f64; 3]; 4] {
        match &self.target {
            Target::TeaBag(b) => {
                let mut w = b.corners_world();
                if let Some(r) = self.look.as_ref().and_then(|l| l.relief.as_ref()) {
                    let (hl, hw) = (b.length / 2.0, b.width / 2.0);
                    let local = [[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]];
                    for (p, l) in w.iter_mut().zip(local) {
                        p[2] = r.height(l[0], l[1], hl, hw, b.seal_width);
                    }
                }
                w
            }
            Target::AprilTags(t) => t.centers_world(),
        }
    }

    /// The bag, mutably, if the target is one.
    pub fn bag_mut(&mut self) -> Option<&mut BagParams> {
        match &mut self.target {
            Target::TeaBag(b) => Some(b),
            Target::AprilTags(_) => None,
        }
    }
}

impl BagParams {
    /// The four corners of the (unrounded) bag rectangle on the table, in
    /// bag order (+x+y, −x+y, −x−y, +x−y), z = 0.
    pub fn corners_world(&self) -> [[f64; 3]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let (hl, hw) = (self.length / 2.0, self.width / 2.0);
        [[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]].map(|[x, y]| {
            [
                self.center[0] + c * x - s * y,
                self.center[1] + s * x + c * y,
                0.0,
            ]
        })
    }
}

impl AprilTagParams {
    /// World positions of the four tag centres (same order as `ids`).
    pub fn centers_world(&self) -> [[f64; 3]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let h = self.spacing / 2.0;
        [[-h, -h], [h, -h], [h, h], [-h, h]].map(|[x, y]| {
            [
                self.center[0] + c * x - s * y,
                self.center[1] + s * x + c * y,
                0.0,
            ]
        })
    }
}
