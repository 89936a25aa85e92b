//! Stop-gap dataset writer for the training package (`train/`): renders
//! seeded scenes in the dataset format of `ibvsd dataset generate`
//! (`images/NNNNN.png`, `labels.csv`, `frames.csv`, `splits/*.txt`), and can
//! write the frozen test set (`sim/testsets/v1.json`) as images in the same
//! format so the Python evaluation can score a model on exactly those images.
//!
//! The product generator is `ibvsd dataset generate`; this example exists so
//! the training loop and its CI step do not depend on it. Images are drawn
//! like the v1 test set (the same subsets, the same pose family) but from a
//! different seed and with wider distance/tilt ranges, so the frozen test set
//! stays unseen.
//!
//! ```text
//! cargo run --release -p ibvs-sim --example train_dataset -- --count 20000 --seed 1 --out data/train
//! cargo run --release -p ibvs-sim --example train_dataset -- --testset sim/testsets/v1.json --out data/v1
//! cargo run --release -p ibvs-sim --example train_dataset -- --count 3500 --seed 16 --photos data/photos --out data/p16
//! ```
//!
//! `--look train` draws renderer-v4 scenes from the training appearance
//! families (`ibvs_sim::render::look`): new papers, prints, pillow shapes,
//! tables, look-alike distractors and light, the bag 20–150 px long, and
//! with `--empty-share F` that share of frames with no tea bag in view
//! (labelled `nan`: nothing to find). It writes `factors.csv` (each image's
//! factor values). `--look held-out-paper` etc. draw held-out families
//! (validation sets; never train on them).
//!
//! `--photos DIR` (a [`PhotoBank`] folder, e.g. written by
//! `python -m train photos`) puts real photographs on tables and
//! distractors ([`PhotoMix::default`] rates, drawn from each image's seed on
//! a separate stream, so the rest of every scene is as without photos) and
//! writes `photos.csv` (which photo each image used) and
//! `photo_bank.txt` (the bank's file names) beside the labels.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use ibvs_sim::render::testset::{self, MotionSpec, PoseSpec, TestImage};
use ibvs_sim::render::{
    Distortion, Intrinsics, LookFactors, Motion, PhotoBank, PhotoMix, RENDERER_VERSION, Renderer,
    Scene, SceneParams, Split, look_at_pose,
};
use nalgebra::Isometry3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Folds written to `splits/fold{1..FOLDS}.txt`.
const FOLDS: usize = 7;
/// Share of images in `splits/test.txt` (the rest is `train.txt`).
const TEST_SHARE: f64 = 0.1;
/// Every corner at least this far inside the image (px), as in the test set.
const MARGIN_PX: f64 = 4.0;

struct Args {
    count: usize,
    seed: u64,
    out: PathBuf,
    testset: Option<PathBuf>,
    mix: Mix,
    photos: Option<PathBuf>,
    look: Option<Split>,
    empty_share: f64,
}

/// How often each subset is drawn. `Default` is the mix the shipped model
/// was first trained on (40 % general, 10 % each test subset); `Hard`
/// weights the subsets where that model made its largest errors (tea-bag
/// look-alike and occluding distractors, low light, steep views, shadows)
/// for fine-tuning. The default's random stream is unchanged, so seeded
/// datasets written before `--mix` existed are reproduced exactly.
#[derive(Clone, Copy, PartialEq)]
enum Mix {
    Default,
    Hard,
}

/// `Mix::Hard` weights in twentieths: distractors 30 %, low light 20 %,
/// shadow over a corner 15 %, general 15 %, steep view 10 %, clean 5 %,
/// motion blur 5 %.
const HARD_MIX: [(&str, u32); 7] = [
    ("distractors", 6),
    ("low_light", 4),
    ("shadow_corner", 3),
    ("general", 3),
    ("steep_view", 2),
    ("clean", 1),
    ("motion_blur", 1),
];

fn parse_args() -> Result<Args> {
    let mut a = Args {
        count: 1000,
        seed: 1,
        out: PathBuf::new(),
        testset: None,
        mix: Mix::Default,
        photos: None,
        look: None,
        empty_share: 0.0,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || it.next().with_context(|| format!("{k}: missing value"));
        match k.as_str() {
            "--count" => a.count = v()?.parse().context("--count")?,
            "--seed" => a.seed = v()?.parse().context("--seed")?,
            "--out" => a.out = PathBuf::from(v()?),
            "--testset" => a.testset = Some(PathBuf::from(v()?)),
            "--photos" => a.photos = Some(PathBuf::from(v()?)),
            "--look" => {
                let n = v()?;
                a.look = Some(Split::from_name(&n).with_context(|| {
                    format!("--look: unknown families {n:?} (train, held-out-paper, held-out-table, held-out-font, held-out-all)")
                })?)
            }
            "--empty-share" => a.empty_share = v()?.parse().context("--empty-share")?,
            "--mix" => {
                a.mix = match v()?.as_str() {
                    "default" => Mix::Default,
                    "hard" => Mix::Hard,
                    m => bail!("--mix: unknown mix {m:?} (default, hard)"),
                }
            }
            _ => bail!(
                "unknown argument {k} (--count N --seed S --out DIR [--mix default|hard] [--look FAMILIES [--empty-share F]] [--photos DIR] [--testset FILE])"
            ),
        }
    }
    if a.out.as_os_str().is_empty() {
        bail!("--out DIR is required");
    }
    Ok(a)
}

/// One training image drawn like `testset::generate_v1`, wider ranges.
/// `general` is not a test subset: `testset::subset_ranges` gives it the
/// default scene ranges (the general mix).
fn draw(rng: &mut ChaCha8Rng, k: Intrinsics, id: usize, mix: Mix) -> TestImage {
    loop {
        let subset = match mix {
            Mix::Default => match rng.random_range(0..10) {
                0..=3 => "general",
                4 => "clean",
                5 => "low_light",
                6 => "shadow_corner",
                7 => "distractors",
                8 => "motion_blur",
                _ => "steep_view",
            },
            Mix::Hard => {
                let total: u32 = HARD_MIX.iter().map(|(_, w)| w).sum();
                let mut r = rng.random_range(0..total);
                let mut pick = HARD_MIX[0].0;
                for (name, w) in HARD_MIX {
                    if r < w {
                        pick = name;
                        break;
                    }
                    r -= w;
                }
                pick
            }
        };
        let seed: u64 = rng.random();
        let scene = SceneParams::random(seed, &testset::subset_ranges(subset));
        let Some(bag) = scene.bag().cloned() else {
            continue;
        };
        let (tilt_lo, tilt_hi) = if subset == "steep_view" {
            (0.5, 1.0)
        } else {
            (0.0, 0.7)
        };
        for _ in 0..200 {
            let d = rng.random_range(0.10..0.40);
            let tilt = rng.random_range(tilt_lo..tilt_hi);
            let az = std::f64::consts::PI + rng.random_range(-1.4..1.4);
            let roll = rng.random_range(-0.6..0.6);
            let aim = [
                bag.center[0] + rng.random_range(-0.025..0.025),
                bag.center[1] + rng.random_range(-0.025..0.025),
                0.0,
            ];
            let pose = look_at_pose(aim, d, tilt, az, roll);
            let mut t = TestImage {
                id: format!("{id:05}"),
                subset: subset.to_owned(),
                seed,
                pose: PoseSpec::from_isometry(&pose),
                motion: None,
                look: None,
                intrinsics: Some(k),
                renderer_version: RENDERER_VERSION,
            };
            let gt = testset::ground_truth(&t);
            let inside = gt.corners.iter().all(|c| {
                c[0] >= MARGIN_PX
                    && c[0] <= f64::from(k.width) - MARGIN_PX
                    && c[1] >= MARGIN_PX
                    && c[1] <= f64::from(k.height) - MARGIN_PX
            });
            if !inside {
                continue;
            }
            if subset == "motion_blur" || rng.random_bool(0.1) {
                t.motion = Some(MotionSpec::from(Motion::random_exposure(
                    rng,
                    [0.004, 0.02],
                )));
            }
            return t;
        }
    }
}

/// Render `t`, with photos from `bank` when given; returns the ground truth
/// and a `photos.csv` row (`table_photo,distractor_photos` with `;` between
/// distractors' names, empty where none).
fn render(
    t: &TestImage,
    bank: Option<&PhotoBank>,
    buf: &mut [u8],
) -> Result<(ibvs_sim::render::GroundTruth, String)> {
    let Some(bank) = bank else {
        return Ok((testset::render_test_image(t, buf)?, String::new()));
    };
    let mut p = t.scene_params();
    p.add_photos(t.seed, &bank.names(), &PhotoMix::default());
    let gt = testset::render_test_scene(t, &Scene::with_photos(&p, Some(bank))?, buf)?;
    let table = p.table.photo.as_ref().map_or("", |r| r.name.as_str());
    let dist: Vec<&str> = p
        .distractors
        .iter()
        .filter_map(|d| d.photo.as_ref().map(|r| r.name.as_str()))
        .collect();
    Ok((gt, format!("{table},{}", dist.join(";"))))
}

/// One renderer-v4 image: a look from `split`'s families on a general
/// scene, the bag 20–150 px long (`testset::bag_view`), or with
/// probability `empty_share` out of view (`testset::empty_view`).
fn draw_v4(
    rng: &mut ChaCha8Rng,
    k: Intrinsics,
    id: usize,
    split: Split,
    empty_share: f64,
) -> TestImage {
    let renderer = Renderer::new(k, Distortion::default()).expect("valid intrinsics");
    loop {
        let empty = rng.random_bool(empty_share);
        let mut t = TestImage {
            id: format!("{id:05}"),
            subset: if empty {
                testset::EMPTY_SUBSET
            } else {
                "general"
            }
            .to_owned(),
            seed: rng.random(),
            pose: PoseSpec::from_isometry(&Isometry3::identity()),
            motion: None,
            look: Some(split),
            intrinsics: Some(k),
            renderer_version: RENDERER_VERSION,
        };
        let p = t.scene_params();
        let Some(bag) = p.bag() else { continue };
        let view = if empty {
            testset::empty_view(rng, &renderer, &p, bag.center)
        } else {
            testset::bag_view(rng, &renderer, &p, bag.center, bag.length)
        };
        let Some(pose) = view else { continue };
        t.pose = PoseSpec::from_isometry(&pose);
        if rng.random_bool(0.1) {
            t.motion = Some(MotionSpec::from(Motion::random_exposure(
                rng,
                [0.004, 0.02],
            )));
        }
        return t;
    }
}

fn write_dataset(
    out: &Path,
    images: &[TestImage],
    split_seed: u64,
    bank: Option<&PhotoBank>,
) -> Result<()> {
    let img_dir = out.join("images");
    std::fs::create_dir_all(&img_dir).with_context(|| format!("{}", img_dir.display()))?;
    std::fs::create_dir_all(out.join("splits"))?;
    let mut labels = String::from("file,x1,y1,x2,y2,x3,y3,x4,y4\n");
    // `ibvsd dataset` columns; the pose is drawn directly (no joint angles:
    // q = 0), every image is its own trajectory, `condition` = subset.
    let mut frames = String::from("file,trajectory,q1,q2,q3,q4,scene_seed,source,condition\n");
    let mut photos = String::from("file,table_photo,distractor_photos\n");
    let mut factors = format!("file,{},empty,bag_px\n", LookFactors::CSV_HEADER);
    let mut files = Vec::with_capacity(images.len());
    for (i, t) in images.iter().enumerate() {
        let k = t.intrinsics.unwrap_or_else(Intrinsics::zed_mini_320x180);
        let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
        let (gt, photo_row) =
            render(t, bank, &mut buf).with_context(|| format!("render {}", t.id))?;
        let file = format!("images/{i:05}.png");
        image::save_buffer(
            out.join(&file),
            &buf,
            k.width,
            k.height,
            image::ColorType::Rgb8,
        )
        .with_context(|| format!("write {file}"))?;
        let rel = gt.relative(k.width, k.height);
        write!(labels, "{file}")?;
        for c in rel {
            if t.is_empty() {
                labels.push_str(",nan,nan");
            } else {
                write!(labels, ",{:.7},{:.7}", c[0], c[1])?;
            }
        }
        labels.push('\n');
        if let Some(f) = t.scene_params().look.map(|l| l.factors) {
            let c = &gt.corners;
            let long = (0..4)
                .map(|i| (c[i][0] - c[(i + 1) % 4][0]).hypot(c[i][1] - c[(i + 1) % 4][1]))
                .fold(0.0_f64, f64::max);
            writeln!(
                factors,
                "{file},{},{},{:.1}",
                f.csv_row(),
                t.is_empty(),
                long
            )?;
        }
        writeln!(
            frames,
            "{file},{i},0,0,0,0,{},sim-look-at,{}",
            t.seed, t.subset
        )?;
        if bank.is_some() {
            writeln!(photos, "{file},{photo_row}")?;
        }
        files.push(file);
        if (i + 1) % 1000 == 0 {
            eprintln!("{} / {}", i + 1, images.len());
        }
    }
    std::fs::write(out.join("labels.csv"), labels)?;
    std::fs::write(out.join("frames.csv"), frames)?;
    if images.iter().any(|t| t.look.is_some()) {
        std::fs::write(out.join("factors.csv"), factors)?;
    }
    if let Some(bank) = bank {
        std::fs::write(out.join("photos.csv"), photos)?;
        let names: String = bank.names().iter().map(|n| format!("{n}\n")).collect();
        std::fs::write(out.join("photo_bank.txt"), names)?;
    }
    // Every image is its own trajectory here, so a seeded shuffle is a valid split.
    let mut rng = ChaCha8Rng::seed_from_u64(split_seed ^ 0x5B11_7000);
    let mut order: Vec<usize> = (0..files.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let n_test = ((files.len() as f64) * TEST_SHARE).round() as usize;
    let list = |ix: &[usize]| {
        let mut v: Vec<usize> = ix.to_vec();
        v.sort();
        v.iter()
            .map(|&i| format!("{}\n", files[i]))
            .collect::<String>()
    };
    std::fs::write(out.join("splits/test.txt"), list(&order[..n_test]))?;
    std::fs::write(out.join("splits/train.txt"), list(&order[n_test..]))?;
    for f in 0..FOLDS {
        let ix: Vec<usize> = order
            .iter()
            .enumerate()
            .filter(|(j, _)| j % FOLDS == f)
            .map(|(_, &i)| i)
            .collect();
        std::fs::write(out.join(format!("splits/fold{}.txt", f + 1)), list(&ix))?;
    }
    Ok(())
}

fn main() -> Result<()> {
    let a = parse_args()?;
    let images = match &a.testset {
        Some(p) => testset::load(p).with_context(|| format!("{}", p.display()))?,
        None => {
            let k = Intrinsics::zed_mini_320x180();
            let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
            match a.look {
                None => (0..a.count).map(|i| draw(&mut rng, k, i, a.mix)).collect(),
                Some(split) => (0..a.count)
                    .map(|i| draw_v4(&mut rng, k, i, split, a.empty_share))
                    .collect(),
            }
        }
    };
    let bank = match &a.photos {
        Some(d) => Some(PhotoBank::load(d)?),
        None => None,
    };
    write_dataset(&a.out, &images, a.seed, bank.as_ref())?;
    eprintln!("wrote {} images to {}", images.len(), a.out.display());
    Ok(())
}
