//! Renderer version 4: appearance randomisation with held-out families.
//!
//! Why: a model trained on renderer v3 learnt one tea bag (cream, rounded,
//! grey-printed) on four procedural tables, and found 26 of 100 tea bags
//! in an independent renderer's frames. Version 4 varies what a user's tea
//! bag and table vary in: paper (white, cream, kraft, coloured), a paper
//! pillow's shape (bulge, curled corners and edges), its print (labels,
//! brand blocks, text in real fonts), corner rounding, size and aspect,
//! tables (wood grain and planks, stripes, gingham check, stone, paint,
//! laminate), look-alike distractors (cards, tags, coasters, cups), and
//! light (hard and soft shadows, coloured light, exposure).
//!
//! Every factor's values are split into *training* families and
//! *held-out* families ([`Split`]): kraft paper, check cloth and the DejaVu
//! Serif font are never drawn for training, so a test set drawn from them
//! (`sim/testsets/v2.json`) measures generalisation to appearances the
//! model never saw, not recall of the renderer.
//!
//! [`SceneParams::apply_look`] draws a look from its own seeded stream
//! (`seed ^` [`LOOK_STREAM`]), so the scene [`SceneParams::random`] drew is
//! otherwise unchanged and renderer-v3 scenes (no `look`) render exactly as
//! before. It returns the [`LookFactors`] that datasets record per image.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::scene::{
    BagParams, Distractor, DistractorShape, Pattern, SceneParams, Shadow, TableKind, TagParams,
};

/// Salt of the look's random stream (`seed ^ LOOK_STREAM`).
pub const LOOK_STREAM: u64 = 0x4C00_4B56_3400_0004;

/// Which families a look may draw from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Split {
    /// Training families only.
    Train,
    /// Held-out paper (kraft) on any training table, training fonts.
    HeldOutPaper,
    /// Held-out table (check cloth), training paper and fonts.
    HeldOutTable,
    /// Held-out font (DejaVu Serif) in the print, training paper and tables.
    HeldOutFont,
    /// Every held-out family at once.
    HeldOutAll,
}

impl Split {
    /// Every split, training first.
    pub const ALL: [Split; 5] = [
        Split::Train,
        Split::HeldOutPaper,
        Split::HeldOutTable,
        Split::HeldOutFont,
        Split::HeldOutAll,
    ];

    /// The name used in configs and test sets.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::HeldOutPaper => "held-out-paper",
            Split::HeldOutTable => "held-out-table",
            Split::HeldOutFont => "held-out-font",
            Split::HeldOutAll => "held-out-all",
        }
    }

    /// The split of `name` ([`Split::name`]).
    pub fn from_name(name: &str) -> Option<Split> {
        Split::ALL.into_iter().find(|s| s.name() == name)
    }

    fn paper(self) -> &'static [PaperFamily] {
        match self {
            Split::HeldOutPaper | Split::HeldOutAll => &[PaperFamily::Kraft],
            _ => &PaperFamily::TRAIN,
        }
    }

    fn table(self) -> &'static [TableFamily] {
        match self {
            Split::HeldOutTable | Split::HeldOutAll => &[TableFamily::Check],
            _ => &TableFamily::TRAIN,
        }
    }

    fn font(self) -> &'static [Font] {
        match self {
            Split::HeldOutFont | Split::HeldOutAll => &Font::HELD_OUT,
            _ => &Font::TRAIN,
        }
    }

    /// Whether the print must be text (the held-out font must show).
    fn text_only(self) -> bool {
        matches!(self, Split::HeldOutFont | Split::HeldOutAll)
    }
}

/// The tea bag's paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PaperFamily {
    /// Bleached filter paper: tea shows through most.
    White,
    /// Unbleached, the common cream.
    Cream,
    /// Brown kraft paper (held out).
    Kraft,
    /// Dyed paper (green, pink, blue, yellow).
    Coloured,
}

impl PaperFamily {
    const TRAIN: [PaperFamily; 3] = [
        PaperFamily::White,
        PaperFamily::Cream,
        PaperFamily::Coloured,
    ];

    /// Lower-case name (recorded per image).
    pub fn name(self) -> &'static str {
        match self {
            PaperFamily::White => "white",
            PaperFamily::Cream => "cream",
            PaperFamily::Kraft => "kraft",
            PaperFamily::Coloured => "coloured",
        }
    }
}

/// The table's family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TableFamily {
    /// Continuous wood grain.
    Grain,
    /// Wooden planks with seams.
    Planks,
    /// Striped cloth.
    Stripes,
    /// Gingham check (held out).
    Check,
    /// Stone or concrete.
    Stone,
    /// Painted, plain.
    Paint,
    /// Speckled laminate.
    Laminate,
    /// Woven cloth.
    Weave,
}

impl TableFamily {
    const TRAIN: [TableFamily; 7] = [
        TableFamily::Grain,
        TableFamily::Planks,
        TableFamily::Stripes,
        TableFamily::Stone,
        TableFamily::Paint,
        TableFamily::Laminate,
        TableFamily::Weave,
    ];

    /// Lower-case name (recorded per image).
    pub fn name(self) -> &'static str {
        match self {
            TableFamily::Grain => "grain",
            TableFamily::Planks => "planks",
            TableFamily::Stripes => "stripes",
            TableFamily::Check => "check",
            TableFamily::Stone => "stone",
            TableFamily::Paint => "paint",
            TableFamily::Laminate => "laminate",
            TableFamily::Weave => "weave",
        }
    }

    fn kind(self) -> TableKind {
        match self {
            TableFamily::Grain => TableKind::Wood,
            TableFamily::Planks => TableKind::Planks,
            TableFamily::Stripes => TableKind::Stripes,
            TableFamily::Check => TableKind::Check,
            TableFamily::Stone => TableKind::Stone,
            TableFamily::Paint => TableKind::Plain,
            TableFamily::Laminate => TableKind::Laminate,
            TableFamily::Weave => TableKind::Cloth,
        }
    }
}

/// A font of the print (Debian's fonts-dejavu-core, pinned by SHA-1 in
/// `render::fonts`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Font {
    /// DejaVu Sans.
    Sans,
    /// DejaVu Sans Bold.
    SansBold,
    /// DejaVu Sans Mono.
    SansMono,
    /// DejaVu Serif (held out).
    Serif,
    /// DejaVu Serif Bold (held out).
    SerifBold,
}

impl Font {
    const TRAIN: [Font; 3] = [Font::Sans, Font::SansBold, Font::SansMono];
    const HELD_OUT: [Font; 2] = [Font::Serif, Font::SerifBold];

    /// Family name (recorded per image).
    pub fn family(self) -> &'static str {
        match self {
            Font::Sans | Font::SansBold => "dejavu-sans",
            Font::SansMono => "dejavu-sans-mono",
            Font::Serif | Font::SerifBold => "dejavu-serif",
        }
    }
}

/// The bag's print.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Print {
    /// Bare paper.
    None,
    /// Brand blocks: coloured rectangles (a logo band, a box).
    Blocks(Vec<PrintBlock>),
    /// A line of text.
    Text(PrintText),
}

/// A filled rectangle printed on the bag, in the bag frame (m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrintBlock {
    /// Centre (m, bag frame: x along the long side).
    pub center: [f64; 2],
    /// Half sizes (m).
    pub half: [f64; 2],
    /// Ink (linear RGB).
    pub ink: [f32; 3],
}

/// A line of text printed on the bag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrintText {
    /// The characters.
    pub text: String,
    /// The font.
    pub font: Font,
    /// Cap height of the glyphs (m).
    pub height_m: f64,
    /// Centre of the line in the bag frame (m).
    pub center: [f64; 2],
    /// Angle of the baseline from the bag's x axis (rad).
    pub angle: f64,
    /// Ink (linear RGB).
    pub ink: [f32; 3],
}

/// The bag's 3-D shape: a paper pillow over its outline. Heights above
/// the table (m); corners in [`BagParams::corners_world`] order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Relief {
    /// Height of the pillow's middle.
    pub bulge_m: f64,
    /// How far each corner curls up.
    pub corner_curl_m: [f64; 4],
    /// How far each side curls up (+x, +y, −x, −y sides).
    pub edge_curl_m: [f64; 4],
}

impl Relief {
    /// Height of the paper at bag-frame point (lx, ly) of a bag with half
    /// sizes (hl, hw) and seal width `seal`, without the outline clip (the
    /// ground truth's corners are outside a rounded outline).
    pub fn height(&self, lx: f64, ly: f64, hl: f64, hw: f64, seal: f64) -> f64 {
        let (ix, iy) = ((hl - seal).max(1e-4), (hw - seal).max(1e-4));
        let (u, v) = ((lx / ix).abs(), (ly / iy).abs());
        let pillow = if u < 1.0 && v < 1.0 {
            self.bulge_m * (1.0 - u.powi(4)) * (1.0 - v.powi(4))
        } else {
            0.0
        };
        // A dog-ear: the corner's flap rises quadratically from a fold
        // line across the corner (perpendicular to its diagonal), `reach`
        // from the tip along each side.
        let reach = 0.4 * hl.min(hw);
        let signs = [[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]];
        let mut h = pillow;
        for (s, curl) in signs.iter().zip(self.corner_curl_m) {
            let e = (s[0] * lx - hl) + (s[1] * ly - hw);
            if e > -reach {
                h += curl * (1.0 + e.min(0.0) / reach).powi(2);
            }
        }
        let edge_reach = 0.006_f64.min(0.3 * hl.min(hw));
        let dist = [hl - lx, hw - ly, hl + lx, hw + ly];
        for (d, curl) in dist.into_iter().zip(self.edge_curl_m) {
            if d < edge_reach {
                h += curl * (1.0 - d.max(0.0) / edge_reach).powi(2);
            }
        }
        h
    }

    /// The highest the paper can be on the bag's outline (the pillow is
    /// flat at the seal: only the curls lift it).
    pub fn max_outline_height(&self) -> f64 {
        let c = self.corner_curl_m.iter().fold(0.0_f64, |a, b| a.max(*b));
        let e = self.edge_curl_m.iter().fold(0.0_f64, |a, b| a.max(*b));
        c + 2.0 * e
    }

    /// The highest the paper can be.
    pub fn max_height(&self) -> f64 {
        let c = self.corner_curl_m.iter().fold(0.0_f64, |a, b| a.max(*b));
        let e = self.edge_curl_m.iter().fold(0.0_f64, |a, b| a.max(*b));
        self.bulge_m + 2.0 * c + 2.0 * e
    }
}

/// The renderer-v4 parts of a scene that the v3 fields cannot say.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Look {
    /// The bag's print (replaces `BagParams::label` when not `None`).
    pub print: Print,
    /// The bag's 3-D shape.
    pub relief: Option<Relief>,
    /// Colour of the light, a per-channel gain on top of its temperature.
    pub light_tint: [f32; 3],
    /// Fibre contrast of the paper (1 = renderer v3's).
    pub fibre: f32,
    /// The factor values, as recorded per image.
    pub factors: LookFactors,
}

/// The factor values of one look, for per-family tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LookFactors {
    /// The split it was drawn from.
    pub split: Split,
    /// Paper family.
    pub paper: PaperFamily,
    /// Table family.
    pub table: TableFamily,
    /// `none`, `label`, `blocks` or `text`.
    pub print: String,
    /// Font family of a text print, else empty.
    pub font: String,
    /// Look-alike distractors (cards, tags, coasters, cups) in the scene.
    pub lookalikes: u32,
    /// `soft`, `hard` (a sharp cast shadow) or `coloured`.
    pub light: String,
    /// Pillow height and the largest curl (mm).
    pub bulge_mm: f64,
    /// Largest corner or edge curl (mm).
    pub curl_mm: f64,
    /// Corner rounding (mm).
    pub radius_mm: f64,
}

impl LookFactors {
    /// Column names of [`LookFactors::csv_row`].
    pub const CSV_HEADER: &'static str =
        "split,paper,table,print,font,lookalikes,light,bulge_mm,curl_mm,radius_mm";

    /// The factors as one CSV row (no commas inside any field).
    pub fn csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{:.2},{:.2},{:.2}",
            self.split.name(),
            self.paper.name(),
            self.table.name(),
            self.print,
            self.font,
            self.lookalikes,
            self.light,
            self.bulge_mm,
            self.curl_mm,
            self.radius_mm
        )
    }
}

/// Ranges of the v4 bag that a config may set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LookRanges {
    /// Bag long side (m). Default 0.050–0.080 (the paper's 0.065).
    pub length: [f64; 2],
    /// Short side over long side. Default 0.65–0.95 (the paper's 0.77).
    pub aspect: [f64; 2],
    /// Corner rounding (m). Default 0–4 mm.
    pub corner_radius: [f64; 2],
    /// Pillow height (m). Default 1–5 mm.
    pub bulge: [f64; 2],
    /// Largest curl of a corner or side (m). Default 2.5 mm.
    pub curl_max: f64,
    /// Probability of a string and tag.
    pub tag_probability: f64,
    /// Most look-alike distractors.
    pub lookalikes_max: u32,
}

impl Default for LookRanges {
    fn default() -> Self {
        Self {
            length: [0.050, 0.080],
            aspect: [0.65, 0.95],
            corner_radius: [0.0, 0.004],
            bulge: [0.001, 0.005],
            curl_max: 0.0025,
            tag_probability: 0.6,
            lookalikes_max: 3,
        }
    }
}

fn pick<T: Copy>(rng: &mut ChaCha8Rng, v: &[T]) -> T {
    v[rng.random_range(0..v.len())]
}

fn range(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

/// One of [`INKS`], jittered by ±`a`.
fn ink(rng: &mut ChaCha8Rng, a: f32) -> [f32; 3] {
    let c = pick(rng, &INKS);
    vary(rng, c, a)
}

/// A colour jittered by ±`a` in brightness and hue.
fn vary(rng: &mut ChaCha8Rng, c: [f32; 3], a: f32) -> [f32; 3] {
    let g = 1.0 + rng.random_range(-a..a);
    c.map(|v| (v * g * (1.0 + rng.random_range(-a..a) * 0.5)).clamp(0.0, 1.0))
}

/// Bright, saturated ink or card colours (linear RGB).
const INKS: [[f32; 3]; 10] = [
    [0.60, 0.03, 0.03],
    [0.02, 0.10, 0.45],
    [0.03, 0.28, 0.06],
    [0.85, 0.55, 0.01],
    [0.02, 0.02, 0.02],
    [0.45, 0.06, 0.35],
    [0.85, 0.22, 0.02],
    [0.02, 0.30, 0.35],
    [0.25, 0.12, 0.04],
    [0.80, 0.78, 0.74],
];

/// Brand-like words for the text print (no commas: they go into CSVs).
const WORDS: [&str; 16] = [
    "EARL GREY",
    "Green Tea",
    "CHAMOMILE",
    "Breakfast",
    "Rooibos",
    "MINT",
    "Darjeeling",
    "Assam",
    "chai",
    "Lemon & Ginger",
    "ORGANIC",
    "Sencha",
    "Jasmine",
    "BLACK TEA",
    "Fruit Infusion",
    "No. 7",
];

fn paper_colour(rng: &mut ChaCha8Rng, f: PaperFamily) -> [f32; 3] {
    let base = match f {
        PaperFamily::White => [0.86, 0.86, 0.84],
        PaperFamily::Cream => [0.80, 0.76, 0.64],
        PaperFamily::Kraft => {
            let t = rng.random_range(0.0..1.0_f32);
            [0.42 - 0.12 * t, 0.26 - 0.09 * t, 0.13 - 0.05 * t]
        }
        PaperFamily::Coloured => {
            const DYES: [[f32; 3]; 5] = [
                [0.35, 0.62, 0.30],
                [0.80, 0.45, 0.50],
                [0.35, 0.50, 0.75],
                [0.85, 0.75, 0.25],
                [0.70, 0.35, 0.15],
            ];
            pick(rng, &DYES)
        }
    };
    vary(rng, base, 0.06)
}

impl SceneParams {
    /// Make this a renderer-v4 scene: draw a look from `seed`'s look
    /// stream with the families of `split` and the bag ranges `ranges`,
    /// set the bag, table, distractors and light it implies, and return
    /// its factors. A scene without a tea bag keeps its target; only the
    /// table, distractors and light change.
    pub fn apply_look(&mut self, seed: u64, split: Split, ranges: &LookRanges) -> LookFactors {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ LOOK_STREAM);
        let paper = pick(&mut rng, split.paper());
        let table = pick(&mut rng, split.table());
        self.table.kind = table.kind();
        self.table.photo = None;
        table_colours(&mut rng, self, table);
        let mut look = Look {
            print: Print::None,
            relief: None,
            light_tint: [1.0; 3],
            fibre: rng.random_range(0.5..2.0),
            factors: LookFactors {
                split,
                paper,
                table,
                print: "none".into(),
                font: String::new(),
                lookalikes: 0,
                light: "soft".into(),
                bulge_mm: 0.0,
                curl_mm: 0.0,
                radius_mm: 0.0,
            },
        };
        let center = self.bag().map(|b| b.center).unwrap_or([0.27, 0.0]);
        if let Some(bag) = self.bag_mut() {
            shape_bag(&mut rng, bag, paper, ranges, &mut look);
            print_bag(&mut rng, bag, split, &mut look);
        }
        self.distractors
            .retain(|d| !matches!(d.shape, DistractorShape::Rect { .. }) || d.photo.is_some());
        let n = rng.random_range(0..=ranges.lookalikes_max);
        for _ in 0..n {
            self.distractors.push(lookalike(&mut rng, center));
        }
        look.factors.lookalikes = n;
        light(&mut rng, self, center, &mut look);
        let factors = look.factors.clone();
        self.look = Some(look);
        factors
    }
}

/// The table's colours and feature size for `family`.
fn table_colours(rng: &mut ChaCha8Rng, p: &mut SceneParams, family: TableFamily) {
    let t = &mut p.table;
    let (a, b, scale) = match family {
        TableFamily::Grain | TableFamily::Planks => {
            let k = rng.random_range(0.0..1.0_f32);
            let a = [0.55 - 0.4 * k, 0.34 - 0.27 * k, 0.16 - 0.13 * k];
            let b = a.map(|v| v * rng.random_range(0.5..0.75));
            let s = if family == TableFamily::Planks {
                rng.random_range(0.06..0.16)
            } else {
                rng.random_range(0.004..0.012)
            };
            (a, b, s)
        }
        TableFamily::Stripes | TableFamily::Check => {
            let a = ink(rng, 0.15);
            let light = vary(rng, [0.8, 0.8, 0.78], 0.1);
            (a, light, rng.random_range(0.006..0.03))
        }
        TableFamily::Stone => {
            let g = rng.random_range(0.15..0.65_f32);
            let a = vary(rng, [g, g * 0.98, g * 0.95], 0.1);
            (
                a,
                a.map(|v| v * rng.random_range(0.5..0.85)),
                rng.random_range(0.01..0.05),
            )
        }
        TableFamily::Paint | TableFamily::Laminate | TableFamily::Weave => {
            let a = if rng.random_bool(0.5) {
                ink(rng, 0.15).map(|v| 0.1 + 0.8 * v)
            } else {
                let g = rng.random_range(0.05..0.8_f32);
                [g, g, g * 0.97]
            };
            let s = match family {
                TableFamily::Laminate => rng.random_range(0.0006..0.0015),
                TableFamily::Weave => rng.random_range(0.0025..0.005),
                _ => rng.random_range(0.02..0.08),
            };
            (a, a.map(|v| v * 0.8), s)
        }
    };
    t.color_a = a;
    t.color_b = b;
    t.feature_scale = scale;
    t.roughness = rng.random_range(0.1..0.7);
}

/// Size, aspect, corners, paper, tea and the 3-D pillow of the bag.
fn shape_bag(
    rng: &mut ChaCha8Rng,
    bag: &mut BagParams,
    paper: PaperFamily,
    ranges: &LookRanges,
    look: &mut Look,
) {
    bag.length = range(rng, ranges.length);
    bag.width = bag.length * range(rng, ranges.aspect);
    bag.seal_width = rng.random_range(0.002..0.006);
    bag.corner_radius = range(rng, ranges.corner_radius).min(0.45 * bag.width);
    bag.paper = paper_colour(rng, paper);
    // Tea shows through thin white paper most, barely through kraft.
    bag.tea_amount = match paper {
        PaperFamily::White => rng.random_range(0.4..0.8),
        PaperFamily::Kraft => rng.random_range(0.05..0.25),
        _ => rng.random_range(0.2..0.6),
    };
    bag.tea = vary(rng, [0.20, 0.10, 0.04], 0.25);
    if !rng.random_bool(ranges.tag_probability) {
        bag.tag = None;
    } else if let Some(t) = &mut bag.tag {
        t.offset[0] = bag.length / 2.0 + rng.random_range(0.015..0.06) + t.size[1] / 2.0;
        t.color = if rng.random_bool(0.5) {
            ink(rng, 0.1)
        } else {
            bag.paper
        };
    } else {
        bag.tag = Some(TagParams {
            offset: [bag.length / 2.0 + 0.03, rng.random_range(-0.02..0.02)],
            yaw: rng.random_range(-0.8..0.8),
            size: [
                rng.random_range(0.016..0.026),
                rng.random_range(0.02..0.032),
            ],
            color: ink(rng, 0.1),
            ink: ink(rng, 0.1),
            string_bow: rng.random_range(-0.012..0.012),
        });
    }
    let curl = |rng: &mut ChaCha8Rng| {
        if rng.random_bool(0.4) {
            rng.random_range(0.0..ranges.curl_max.max(1e-6))
        } else {
            0.0
        }
    };
    let relief = Relief {
        bulge_m: range(rng, ranges.bulge),
        corner_curl_m: std::array::from_fn(|_| curl(rng)),
        edge_curl_m: std::array::from_fn(|_| 0.5 * curl(rng)),
    };
    let f = &mut look.factors;
    f.bulge_mm = 1e3 * relief.bulge_m;
    f.curl_mm = 1e3
        * relief
            .corner_curl_m
            .iter()
            .chain(&relief.edge_curl_m)
            .fold(0.0_f64, |a, b| a.max(*b));
    f.radius_mm = 1e3 * bag.corner_radius;
    look.relief = Some(relief);
}

/// The bag's print: none, the v3 label, brand blocks or a line of text.
fn print_bag(rng: &mut ChaCha8Rng, bag: &mut BagParams, split: Split, look: &mut Look) {
    let kind = if split.text_only() {
        3
    } else {
        rng.random_range(0..4)
    };
    bag.label = None;
    let (hl, hw) = (
        bag.length / 2.0 - bag.seal_width,
        bag.width / 2.0 - bag.seal_width,
    );
    let text_ink = ink(rng, 0.1);
    look.print = match kind {
        0 => Print::None,
        1 => {
            bag.label = Some(text_ink);
            Print::None
        }
        2 => Print::Blocks(
            (0..rng.random_range(1..4))
                .map(|_| {
                    let half = [
                        rng.random_range(0.2..0.9) * hl,
                        rng.random_range(0.1..0.5) * hw,
                    ];
                    PrintBlock {
                        center: [
                            rng.random_range(-1.0..1.0) * (hl - half[0]).max(0.0),
                            rng.random_range(-1.0..1.0) * (hw - half[1]).max(0.0),
                        ],
                        half,
                        ink: ink(rng, 0.1),
                    }
                })
                .collect(),
        ),
        _ => {
            let font = pick(rng, split.font());
            look.factors.font = font.family().into();
            Print::Text(PrintText {
                text: WORDS[rng.random_range(0..WORDS.len())].into(),
                font,
                height_m: rng.random_range(0.003..0.008),
                center: [
                    rng.random_range(-0.3..0.3) * hl,
                    rng.random_range(-0.5..0.5) * hw,
                ],
                angle: if rng.random_bool(0.25) {
                    std::f64::consts::FRAC_PI_2
                } else {
                    rng.random_range(-0.15..0.15)
                },
                ink: text_ink,
            })
        }
    };
    look.factors.print = ["none", "label", "blocks", "text"][kind].into();
}

/// A distractor that looks like a tea bag's outline: a card or print of
/// similar size, a paper tag, a coaster or a cup.
fn lookalike(rng: &mut ChaCha8Rng, center: [f64; 2]) -> Distractor {
    let (shape, pattern) = match rng.random_range(0..4) {
        0 => (
            DistractorShape::Rect {
                half: [
                    rng.random_range(0.022..0.045),
                    rng.random_range(0.016..0.035),
                ],
                radius: rng.random_range(0.0..0.004),
            },
            pick(rng, &[Pattern::Solid, Pattern::Print, Pattern::Stripes]),
        ),
        1 => (
            DistractorShape::Rect {
                half: [
                    rng.random_range(0.008..0.014),
                    rng.random_range(0.010..0.016),
                ],
                radius: rng.random_range(0.0..0.001),
            },
            Pattern::Print,
        ),
        2 => (
            DistractorShape::Disc {
                radius: rng.random_range(0.04..0.055),
            },
            pick(rng, &[Pattern::Solid, Pattern::Stripes]),
        ),
        _ => (
            DistractorShape::Disc {
                radius: rng.random_range(0.035..0.045),
            },
            Pattern::Cup,
        ),
    };
    let dist = rng.random_range(0.05..0.15);
    let ang = rng.random_range(0.0..std::f64::consts::TAU);
    let paperish = rng.random_bool(0.5);
    Distractor {
        shape,
        center: [center[0] + dist * ang.cos(), center[1] + dist * ang.sin()],
        yaw: rng.random_range(0.0..std::f64::consts::TAU),
        color: if paperish {
            let f = pick(rng, &PaperFamily::TRAIN);
            paper_colour(rng, f)
        } else {
            ink(rng, 0.15)
        },
        color2: ink(rng, 0.15),
        pattern,
        above_target: rng.random_bool(0.1),
        photo: None,
    }
}

/// Exposure, a soft or hard cast shadow (often across the bag) and the
/// light's colour.
fn light(rng: &mut ChaCha8Rng, p: &mut SceneParams, center: [f64; 2], look: &mut Look) {
    p.lighting.exposure = rng.random_range(0.45..1.5);
    p.lighting.ambient = rng.random_range(0.25..0.6);
    p.lighting.directional = rng.random_range(0.2..0.8);
    p.lighting.azimuth = rng.random_range(0.0..std::f64::consts::TAU);
    let kind = rng.random_range(0..3);
    if kind == 1 || rng.random_bool(0.3) {
        let hard = kind == 1;
        let at = [
            center[0] + rng.random_range(-0.03..0.03),
            center[1] + rng.random_range(-0.03..0.03),
        ];
        let mut s = Shadow::over_point(
            at,
            rng.random_range(0.0..std::f64::consts::TAU),
            rng.random_range(0.01..0.04),
            if hard {
                rng.random_range(0.0003..0.0015)
            } else {
                rng.random_range(0.004..0.015)
            },
        );
        s.strength = rng.random_range(0.5..0.95);
        p.shadow = Some(s);
    }
    if kind == 2 {
        look.light_tint = std::array::from_fn(|_| rng.random_range(0.7..1.3));
    }
    look.factors.light = ["soft", "hard", "coloured"][kind].into();
}
