//! `ibvsd dataset augment`: each image four times — as is, rotated by 180°,
//! flipped horizontally and flipped vertically — with the corners
//! relabelled (DESIGN.md, new order taken from old indices, 1-based):
//! horizontal flip x' = 1 − x → `[2,1,4,3]`; vertical flip y' = 1 − y →
//! `[4,3,2,1]`; 180° rotation x' = 1 − x, y' = 1 − y → `[3,4,1,2]`.
//!
//! The pixel transforms are exact in the continuous convention: pixel i
//! covers [i, i+1) and goes to W−1−i, which covers [W−1−i, W−i), so a point
//! at u goes to W − u and its relative coordinate x to 1 − x. No
//! resampling, no rounding.
//!
//! The permutations are what the ordering rule gives for a bag whose sides
//! are roughly along the image axes. For a bag turned near 45° the rule's
//! corner 1 (smallest u + v) can be a different corner of the mirrored
//! quadrilateral; the labels must follow the rule (the network is trained
//! on it), so the transformed corners are put in rule order and such cases
//! are counted in [`AugmentSummary::reordered`].
//!
//! Copies keep their source's trajectory, so `split` (and the carried-over
//! split lists, where each source's copies replace it in the same list)
//! keep them in their source's split and fold.

use std::path::Path;

use serde::Serialize;

use super::DatasetError;
use super::format::{
    self, FRAMES_CSV, FrameRow, FramesTable, LABELS_CSV, LabelRow, META_JSON, SPLITS_DIR,
    image_name,
};

/// One of the four image transforms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Transform {
    /// The original.
    Identity,
    /// 180° rotation.
    Rot180,
    /// Mirror left–right.
    HFlip,
    /// Mirror top–bottom.
    VFlip,
}

/// The transforms `augment` writes, in output order.
pub const TRANSFORMS: [Transform; 4] = [
    Transform::Identity,
    Transform::Rot180,
    Transform::HFlip,
    Transform::VFlip,
];

impl Transform {
    /// Name written to frames.csv's `augment` column.
    pub fn name(self) -> &'static str {
        match self {
            Transform::Identity => "none",
            Transform::Rot180 => "rot180",
            Transform::HFlip => "hflip",
            Transform::VFlip => "vflip",
        }
    }

    /// DESIGN.md's relabelling, 0-based: new corner j is old corner
    /// `permutation()[j]`.
    pub fn permutation(self) -> [usize; 4] {
        match self {
            Transform::Identity => [0, 1, 2, 3],
            Transform::Rot180 => [2, 3, 0, 1],
            Transform::HFlip => [1, 0, 3, 2],
            Transform::VFlip => [3, 2, 1, 0],
        }
    }

    fn flips(self) -> (bool, bool) {
        match self {
            Transform::Identity => (false, false),
            Transform::Rot180 => (true, true),
            Transform::HFlip => (true, false),
            Transform::VFlip => (false, true),
        }
    }

    /// A relative point under the transform.
    pub fn point(self, p: [f64; 2]) -> [f64; 2] {
        let (fx, fy) = self.flips();
        [
            if fx { 1.0 - p[0] } else { p[0] },
            if fy { 1.0 - p[1] } else { p[1] },
        ]
    }

    /// The transformed image (RGB8, W × H).
    pub fn image(self, width: u32, height: u32, rgb: &[u8]) -> Vec<u8> {
        let (w, h) = (width as usize, height as usize);
        let (fx, fy) = self.flips();
        let mut out = vec![0u8; rgb.len()];
        for y in 0..h {
            let sy = if fy { h - 1 - y } else { y };
            let src = &rgb[3 * w * sy..3 * w * (sy + 1)];
            let dst = &mut out[3 * w * y..3 * w * (y + 1)];
            if fx {
                for x in 0..w {
                    let s = 3 * (w - 1 - x);
                    dst[3 * x..3 * x + 3].copy_from_slice(&src[s..s + 3]);
                }
            } else {
                dst.copy_from_slice(src);
            }
        }
        out
    }

    /// The transformed corners (relative) in rule order, and for each new
    /// corner the old corner it is (equal to [`Transform::permutation`]
    /// unless the rule picks another corner 1). The rule is evaluated in
    /// pixels of the `width` × `height` image: "smallest u + v" is not the
    /// smallest x + y of relative coordinates when W ≠ H.
    pub fn corners(
        self,
        c: &[[f64; 2]; 4],
        width: u32,
        height: u32,
    ) -> ([[f64; 2]; 4], [usize; 4]) {
        let moved = c.map(|p| self.point(p));
        let (w, h) = (f64::from(width), f64::from(height));
        let px = moved.map(|[x, y]| [x * w, y * h]);
        let order = ibvs_sim::render::corner_order(&px);
        (order.map(|i| moved[i]), order)
    }
}

/// What `augment` did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AugmentSummary {
    /// Source images.
    pub sources: usize,
    /// Images written (4 per source).
    pub images: usize,
    /// Labels whose rule order differs from DESIGN.md's permutation (bags
    /// near 45°), put in rule order.
    pub reordered: usize,
    /// Split lists carried over.
    pub lists: Vec<String>,
}

/// Names of per-corner extra columns that are permuted with the corners.
const PER_CORNER: [&str; 2] = ["visible", "depth"];

fn permute_extra(table: &FramesTable, row: &FrameRow, order: [usize; 4]) -> Vec<String> {
    let mut extra = row.extra.clone();
    for base in PER_CORNER {
        let cols: Option<Vec<usize>> = (1..=4)
            .map(|k| table.column(&format!("{base}{k}")))
            .collect();
        if let Some(cols) = cols {
            for j in 0..4 {
                extra[cols[j]] = row.extra[cols[order[j]]].clone();
            }
        }
    }
    extra
}

/// The source set as `augment` reads it: labels, the optional meta.json,
/// and frames.csv (made up when absent) with its `augment` column.
struct Source {
    labels: Vec<LabelRow>,
    meta: Option<format::Meta>,
    frames: FramesTable,
    /// The `augment` column of `frames`, added when the source has none.
    aug_col: usize,
    /// For each label row, its row in `frames`.
    frame_of: Vec<usize>,
}

impl Source {
    fn read(dir: &Path) -> Result<Self, DatasetError> {
        format::require_dir(dir)?;
        let labels = format::read_labels(&dir.join(LABELS_CSV))?;
        let meta_path = dir.join(META_JSON);
        let meta = if meta_path.exists() {
            Some(format::read_meta(&meta_path)?)
        } else {
            None
        };
        let frames_path = dir.join(FRAMES_CSV);
        let mut frames = if frames_path.exists() {
            format::read_frames(&frames_path)?
        } else {
            // A labelled set without frames.csv: every image its own group.
            FramesTable {
                extra_columns: Vec::new(),
                rows: labels
                    .iter()
                    .enumerate()
                    .map(|(i, l)| FrameRow {
                        file: l.file.clone(),
                        trajectory: i as u64,
                        q: [0.0; 4],
                        scene_seed: 0,
                        source: l.file.clone(),
                        extra: Vec::new(),
                    })
                    .collect(),
            }
        };
        let aug_col = match frames.column("augment") {
            Some(c) => c,
            None => {
                frames.extra_columns.push("augment".into());
                for r in &mut frames.rows {
                    r.extra.push("none".into());
                }
                frames.extra_columns.len() - 1
            }
        };
        let by_file: std::collections::HashMap<&str, usize> = frames
            .rows
            .iter()
            .enumerate()
            .map(|(i, r)| (r.file.as_str(), i))
            .collect();
        let frame_of: Vec<usize> = labels
            .iter()
            .map(|l| {
                by_file
                    .get(l.file.as_str())
                    .copied()
                    .ok_or_else(|| DatasetError::Inconsistent {
                        path: frames_path.clone(),
                        reason: format!("{} is in labels.csv but not in frames.csv", l.file),
                    })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            labels,
            meta,
            frames,
            aug_col,
            frame_of,
        })
    }

    /// Source image `i` four times, written to `out`: each copy's label
    /// row, frame row, and whether the rule reordered its corners.
    fn augment_one(
        &self,
        dir: &Path,
        out: &Path,
        i: usize,
    ) -> Result<Vec<(LabelRow, FrameRow, bool)>, DatasetError> {
        let l = &self.labels[i];
        let src_path = dir.join(&l.file);
        let (w, h, rgb) = format::load_rgb(&src_path)?;
        if let Some(m) = &self.meta
            && [w, h] != m.size
        {
            return Err(DatasetError::ImageSize {
                path: src_path,
                got_w: w,
                got_h: h,
                want_w: m.size[0],
                want_h: m.size[1],
            });
        }
        let fr = &self.frames.rows[self.frame_of[i]];
        let mut done = Vec::with_capacity(TRANSFORMS.len());
        for (k, t) in TRANSFORMS.iter().enumerate() {
            let file = image_name(TRANSFORMS.len() * i + k);
            let img = t.image(w, h, &rgb);
            format::save_png(&out.join(&file), w, h, &img)?;
            let (corners, order) = t.corners(&l.corners, w, h);
            let mut extra = permute_extra(&self.frames, fr, order);
            let before = &fr.extra[self.aug_col];
            extra[self.aug_col] = match (*t, before.as_str()) {
                (Transform::Identity, _) => before.clone(),
                (_, "none") => t.name().to_string(),
                (_, b) => format!("{b}+{}", t.name()),
            };
            done.push((
                LabelRow {
                    file: file.clone(),
                    corners,
                },
                FrameRow {
                    file,
                    trajectory: fr.trajectory,
                    q: fr.q,
                    scene_seed: fr.scene_seed,
                    source: fr.source.clone(),
                    extra,
                },
                order != t.permutation(),
            ));
        }
        Ok(done)
    }
}

/// Carry the split lists of `dir` over to `out`: each source's copies
/// take its place. Returns the lists' file names.
fn carry_splits(
    dir: &Path,
    out: &Path,
    copies: &std::collections::HashMap<String, Vec<String>>,
) -> Result<Vec<String>, DatasetError> {
    let mut lists = Vec::new();
    let sdir = dir.join(SPLITS_DIR);
    if !sdir.is_dir() {
        return Ok(lists);
    }
    let odir = out.join(SPLITS_DIR);
    std::fs::create_dir_all(&odir).map_err(|e| DatasetError::io(&odir, e))?;
    let mut names: Vec<String> = std::fs::read_dir(&sdir)
        .map_err(|e| DatasetError::io(&sdir, e))?
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".txt"))
        .collect();
    names.sort();
    for name in names {
        let list_path = sdir.join(&name);
        let files = format::read_list(&list_path)?;
        let mut mapped = Vec::with_capacity(TRANSFORMS.len() * files.len());
        for f in &files {
            let c = copies.get(f).ok_or_else(|| DatasetError::Inconsistent {
                path: list_path.clone(),
                reason: format!("{f} is not in labels.csv"),
            })?;
            mapped.extend(c.iter().cloned());
        }
        format::write_list(&odir.join(&name), &mapped)?;
        lists.push(name);
    }
    Ok(lists)
}

/// Augment the dataset in `dir` into `out` (which must not hold one).
/// `threads` 0: one per core. `progress` gets the number of source images
/// finished.
pub fn augment(
    dir: &Path,
    out: &Path,
    threads: usize,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<AugmentSummary, DatasetError> {
    let src = Source::read(dir)?;
    format::create_dataset_dir(out)?;
    let n = src.labels.len();
    let results = crate::parallel::map_indexed(
        n,
        threads,
        || Ok::<_, DatasetError>(()),
        |_, i| {
            let done = src.augment_one(dir, out, i)?;
            progress(1);
            Ok(done)
        },
    )?;
    let mut new_labels = Vec::with_capacity(TRANSFORMS.len() * n);
    let mut new_frames = FramesTable {
        extra_columns: src.frames.extra_columns.clone(),
        rows: Vec::with_capacity(TRANSFORMS.len() * n),
    };
    let mut reordered = 0;
    let mut copies: std::collections::HashMap<String, Vec<String>> = Default::default();
    for (i, done) in results.into_iter().enumerate() {
        for (l, f, re) in done {
            copies
                .entry(src.labels[i].file.clone())
                .or_default()
                .push(l.file.clone());
            reordered += usize::from(re);
            new_labels.push(l);
            new_frames.rows.push(f);
        }
    }
    let lists = carry_splits(dir, out, &copies)?;
    format::write_labels(&out.join(LABELS_CSV), &new_labels)?;
    format::write_frames(&out.join(FRAMES_CSV), &new_frames)?;
    if let Some(mut m) = src.meta {
        m.count = new_labels.len();
        m.augmented = Some(serde_json::json!({
            "tool": "ibvsd dataset augment",
            "from": dir,
            "transforms": TRANSFORMS.map(Transform::name),
            "reordered": reordered,
        }));
        format::write_meta(&out.join(META_JSON), &m)?;
    }
    Ok(AugmentSummary {
        sources: n,
        images: new_labels.len(),
        reordered,
        lists,
    })
}
