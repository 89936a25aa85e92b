//! The on-disk dataset format. This is a contract: the training code
//! (train/), `ibvsd eval` and every `ibvsd dataset` tool read and write
//! exactly this, so change it only together with them.
//!
//! ```text
//! DIR/
//!   images/NNNNN.png     RGB8 PNG, 5 or more digits (00000.png …), all of the
//!                        size in meta.json (default 320x180)
//!   labels.csv           file,x1,y1,x2,y2,x3,y3,x4,y4
//!   frames.csv           file,trajectory,q1,q2,q3,q4,scene_seed,source[,extra…]
//!   meta.json            renderer version, seed, count, size, intrinsics, args
//!   splits/train.txt     one relative file path per line (e.g. images/00012.png)
//!   splits/test.txt
//!   splits/fold1.txt … fold7.txt   (the folds partition train.txt)
//! ```
//!
//! * `file` is relative to `DIR`, with `/` separators (`images/00000.png`);
//!   it never contains a comma, quote or line break.
//! * Coordinates are *relative*: x = u / W, y = v / H, in the continuous
//!   pixel convention (pixel i covers [i, i+1), so x = 0 is the left border
//!   of the image and x = 1 the right one). Corners are ordered TL, TR, BR,
//!   BL by DESIGN.md's rule (corner 1 has the smallest u + v, ties to the
//!   smaller v, then clockwise in the image). Numbers are written in Rust's
//!   shortest round-trip form, so reading gives back the exact `f64`.
//! * In `frames.csv`, `trajectory` groups the frames of one robot trajectory
//!   (the unit `split` keeps together), `q1..q4` are the joint angles in rad
//!   (ROBOTIS convention) the frame was taken at, `scene_seed` the seed of the
//!   scene drawn for it (0 for real recordings) and `source` the file an
//!   augmented copy was made from (the file itself for originals). Columns
//!   after `source` are extra and carried over by the tools; `generate`
//!   writes `augment` (none|rot180|hflip|vflip, `augment` sets it),
//!   `condition` (clean|mixed|low_light|shadow_corner|distractors: the scene
//!   ranges used), `bag_x,bag_y,bag_yaw,bag_length,bag_width` (tea bag
//!   rectangle on the table, m and rad), `tilt_deg` (optical axis from
//!   vertical), `blur` (0/1 motion blur), `jpeg` (quality, 0 = none),
//!   `visible1..visible4` (0/1: corner not covered by an object),
//!   `depth1..depth4` (m, along the optical axis) — per corner in label
//!   order, permuted with the corners by `augment` — `in_image` (1: all
//!   four corners inside the image, always for `generate`) and
//!   `frame_index` (the renderer's noise index).
//! * Lines end with `\n`; the first line is the header; every row has
//!   exactly the header's number of fields.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::DatasetError;

/// Folder of the images.
pub const IMAGES_DIR: &str = "images";
/// Labels file.
pub const LABELS_CSV: &str = "labels.csv";
/// Per-frame metadata file.
pub const FRAMES_CSV: &str = "frames.csv";
/// Dataset description.
pub const META_JSON: &str = "meta.json";
/// Folder of the split lists.
pub const SPLITS_DIR: &str = "splits";
/// Header of `labels.csv`.
pub const LABELS_HEADER: [&str; 9] = ["file", "x1", "y1", "x2", "y2", "x3", "y3", "x4", "y4"];
/// The fixed leading columns of `frames.csv`.
pub const FRAMES_COLUMNS: [&str; 8] = [
    "file",
    "trajectory",
    "q1",
    "q2",
    "q3",
    "q4",
    "scene_seed",
    "source",
];
/// Version of this format, written to meta.json.
pub const FORMAT_VERSION: u32 = 1;

/// The relative path of image number `index`: `images/00042.png`.
pub fn image_name(index: usize) -> String {
    format!("{IMAGES_DIR}/{index:05}.png")
}

/// One row of `labels.csv`: a file and its four relative corners.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelRow {
    /// Image path relative to the dataset folder.
    pub file: String,
    /// TL, TR, BR, BL as (u / W, v / H).
    pub corners: [[f64; 2]; 4],
}

/// One row of `frames.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    /// Image path relative to the dataset folder.
    pub file: String,
    /// Trajectory (group) id.
    pub trajectory: u64,
    /// Joint angles (rad).
    pub q: [f64; 4],
    /// Scene seed.
    pub scene_seed: u64,
    /// The original this row was made from (itself for originals).
    pub source: String,
    /// Values of the extra columns, in [`FramesTable::extra_columns`] order.
    pub extra: Vec<String>,
}

/// The whole of `frames.csv`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FramesTable {
    /// Names of the columns after `source`.
    pub extra_columns: Vec<String>,
    /// The rows, in file order.
    pub rows: Vec<FrameRow>,
}

impl FramesTable {
    /// Index of an extra column by name.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.extra_columns.iter().position(|c| c == name)
    }
}

/// Camera intrinsics the images were rendered (or recorded) with, at the
/// images' resolution: the one camera model's pinhole part (its field names
/// are the meta.json keys).
pub type MetaIntrinsics = ibvs_core::camera::Intrinsics;

/// `meta.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// `ibvs_sim::render::RENDERER_VERSION` of the pixels (sim source).
    pub renderer_version: u32,
    /// Where the images came from (`sim`).
    pub source: String,
    /// Master seed.
    pub seed: u64,
    /// Number of images.
    pub count: usize,
    /// Image size [W, H].
    pub size: [u32; 2],
    /// Intrinsics at that size.
    pub intrinsics: MetaIntrinsics,
    /// Lens distortion (k1, k2, p1, p2, k3) used, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<[f64; 5]>,
    /// The tool and arguments that made the dataset.
    pub generator: serde_json::Value,
    /// For augmented datasets: source folder and transforms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augmented: Option<serde_json::Value>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |e| DatasetError::io(path, e)
}

/// Read a whole text file, naming it in the error.
pub fn read_text(path: &Path, what: &'static str) -> Result<String, DatasetError> {
    match std::fs::read_to_string(path) {
        Ok(t) => Ok(t),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(DatasetError::Missing {
            path: path.to_owned(),
            what,
        }),
        Err(e) => Err(DatasetError::io(path, e)),
    }
}

/// Write a file through a temporary name and rename, so a crash never
/// leaves half a CSV behind.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let tmp = path.with_extension("tmp~");
    {
        let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(bytes).map_err(io(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}

fn check_file_field(path: &Path, line: usize, file: &str) -> Result<(), DatasetError> {
    if file.is_empty() {
        return Err(DatasetError::parse(path, line, "empty file name"));
    }
    if file.contains([',', '"', '\n', '\r', '\\']) || file.starts_with('/') || file.contains("..") {
        return Err(DatasetError::parse(
            path,
            line,
            format!("file {file:?} must be a plain relative path without , \" \\ or .."),
        ));
    }
    Ok(())
}

fn parse_f64(path: &Path, line: usize, column: &str, text: &str) -> Result<f64, DatasetError> {
    let v: f64 = text.trim().parse().map_err(|_| {
        DatasetError::parse(path, line, format!("{column} = {text:?} is not a number"))
    })?;
    if !v.is_finite() {
        return Err(DatasetError::parse(
            path,
            line,
            format!("{column} = {text:?} is not finite"),
        ));
    }
    Ok(v)
}

fn parse_u64(path: &Path, line: usize, column: &str, text: &str) -> Result<u64, DatasetError> {
    text.trim().parse().map_err(|_| {
        DatasetError::parse(
            path,
            line,
            format!("{column} = {text:?} is not an unsigned integer"),
        )
    })
}

/// A CSV's header fields and its body lines with 1-based line numbers.
type CsvLines<'a> = (Vec<&'a str>, Vec<(usize, &'a str)>);

/// Lines of a CSV body with their 1-based line numbers, after checking the
/// header. Blank lines (e.g. a trailing one) are skipped.
fn csv_lines<'a>(
    path: &Path,
    text: &'a str,
    expect_prefix: &[&str],
) -> Result<CsvLines<'a>, DatasetError> {
    let mut lines = text.lines().enumerate();
    let header: Vec<&str> = match lines.next() {
        Some((_, h)) => h.trim_end_matches('\r').split(',').map(str::trim).collect(),
        None => return Err(DatasetError::parse(path, 1, "empty file (no header)")),
    };
    if header.len() < expect_prefix.len() || header[..expect_prefix.len()] != *expect_prefix {
        return Err(DatasetError::parse(
            path,
            1,
            format!(
                "header must start with `{}`, got `{}`",
                expect_prefix.join(","),
                header.join(",")
            ),
        ));
    }
    let body = lines
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty())
        .collect();
    Ok((header, body))
}

/// Parse `labels.csv` text (`path` is for messages).
pub fn parse_labels(path: &Path, text: &str) -> Result<Vec<LabelRow>, DatasetError> {
    let (header, body) = csv_lines(path, text, &LABELS_HEADER)?;
    if header.len() != LABELS_HEADER.len() {
        return Err(DatasetError::parse(
            path,
            1,
            format!("header must be exactly `{}`", LABELS_HEADER.join(",")),
        ));
    }
    let mut seen = std::collections::HashSet::new();
    let mut rows = Vec::with_capacity(body.len());
    for (line, l) in body {
        let f: Vec<&str> = l.split(',').collect();
        if f.len() != 9 {
            return Err(DatasetError::parse(
                path,
                line,
                format!("expected 9 fields (file + 8 coordinates), got {}", f.len()),
            ));
        }
        let file = f[0].trim();
        check_file_field(path, line, file)?;
        if !seen.insert(file.to_owned()) {
            return Err(DatasetError::parse(
                path,
                line,
                format!("{file} is labelled twice"),
            ));
        }
        let mut corners = [[0.0; 2]; 4];
        for k in 0..8 {
            corners[k / 2][k % 2] = parse_f64(path, line, LABELS_HEADER[k + 1], f[k + 1])?;
        }
        rows.push(LabelRow {
            file: file.to_owned(),
            corners,
        });
    }
    Ok(rows)
}

/// Read `labels.csv` (any file in that format).
pub fn read_labels(path: &Path) -> Result<Vec<LabelRow>, DatasetError> {
    let text = read_text(path, "labels file")?;
    parse_labels(path, &text)
}

/// The text of a `labels.csv`.
pub fn labels_to_string(rows: &[LabelRow]) -> String {
    let mut s = String::with_capacity(64 * (rows.len() + 1));
    s.push_str(&LABELS_HEADER.join(","));
    s.push('\n');
    for r in rows {
        s.push_str(&r.file);
        for c in &r.corners {
            s.push_str(&format!(",{},{}", c[0], c[1]));
        }
        s.push('\n');
    }
    s
}

/// Write `labels.csv`.
pub fn write_labels(path: &Path, rows: &[LabelRow]) -> Result<(), DatasetError> {
    write_atomic(path, labels_to_string(rows).as_bytes())
}

/// Parse `frames.csv` text.
pub fn parse_frames(path: &Path, text: &str) -> Result<FramesTable, DatasetError> {
    let (header, body) = csv_lines(path, text, &FRAMES_COLUMNS)?;
    let extra_columns: Vec<String> = header[FRAMES_COLUMNS.len()..]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let n = header.len();
    let mut rows = Vec::with_capacity(body.len());
    for (line, l) in body {
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        if f.len() != n {
            return Err(DatasetError::parse(
                path,
                line,
                format!("expected {n} fields (as the header), got {}", f.len()),
            ));
        }
        check_file_field(path, line, f[0])?;
        check_file_field(path, line, f[7])?;
        let mut q = [0.0; 4];
        for (k, qk) in q.iter_mut().enumerate() {
            *qk = parse_f64(path, line, FRAMES_COLUMNS[k + 2], f[k + 2])?;
        }
        rows.push(FrameRow {
            file: f[0].to_owned(),
            trajectory: parse_u64(path, line, "trajectory", f[1])?,
            q,
            scene_seed: parse_u64(path, line, "scene_seed", f[6])?,
            source: f[7].to_owned(),
            extra: f[8..].iter().map(|s| s.to_string()).collect(),
        });
    }
    Ok(FramesTable {
        extra_columns,
        rows,
    })
}

/// Read `frames.csv`.
pub fn read_frames(path: &Path) -> Result<FramesTable, DatasetError> {
    let text = read_text(path, "frames file")?;
    parse_frames(path, &text)
}

/// The text of a `frames.csv`.
pub fn frames_to_string(table: &FramesTable) -> String {
    let mut s = String::with_capacity(128 * (table.rows.len() + 1));
    s.push_str(&FRAMES_COLUMNS.join(","));
    for c in &table.extra_columns {
        s.push(',');
        s.push_str(c);
    }
    s.push('\n');
    for r in &table.rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{}",
            r.file, r.trajectory, r.q[0], r.q[1], r.q[2], r.q[3], r.scene_seed, r.source
        ));
        for v in &r.extra {
            s.push(',');
            s.push_str(v);
        }
        s.push('\n');
    }
    s
}

/// Write `frames.csv`.
pub fn write_frames(path: &Path, table: &FramesTable) -> Result<(), DatasetError> {
    write_atomic(path, frames_to_string(table).as_bytes())
}

/// Read `meta.json`.
pub fn read_meta(path: &Path) -> Result<Meta, DatasetError> {
    let text = read_text(path, "dataset description meta.json")?;
    serde_json::from_str(&text).map_err(|e| DatasetError::parse(path, e.line(), e.to_string()))
}

/// Write `meta.json` (pretty, with a final newline).
pub fn write_meta(path: &Path, meta: &Meta) -> Result<(), DatasetError> {
    let mut text = serde_json::to_string_pretty(meta).map_err(|e| DatasetError::Inconsistent {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Read a list file (one relative path per line; blank lines and lines
/// starting with `#` are skipped).
pub fn read_list(path: &Path) -> Result<Vec<String>, DatasetError> {
    let text = read_text(path, "file list")?;
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        let l = l.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        check_file_field(path, i + 1, l)?;
        out.push(l.to_owned());
    }
    Ok(out)
}

/// Write a list file.
pub fn write_list(path: &Path, files: &[String]) -> Result<(), DatasetError> {
    let mut s = String::with_capacity(24 * files.len());
    for f in files {
        s.push_str(f);
        s.push('\n');
    }
    write_atomic(path, s.as_bytes())
}

/// The split list files of a dataset with `folds` folds: `train.txt`,
/// `test.txt`, `fold1.txt` … (names only).
pub fn split_names(folds: usize) -> Vec<String> {
    let mut v = vec!["train.txt".to_owned(), "test.txt".to_owned()];
    v.extend((1..=folds).map(|k| format!("fold{k}.txt")));
    v
}

/// Decode an image as RGB8: (width, height, bytes).
pub fn load_rgb(path: &Path) -> Result<(u32, u32, Vec<u8>), DatasetError> {
    let img_err = |reason: String| DatasetError::Image {
        path: path.to_owned(),
        reason,
    };
    let reader = image::ImageReader::open(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            DatasetError::Missing {
                path: path.to_owned(),
                what: "image",
            }
        } else {
            DatasetError::io(path, e)
        }
    })?;
    let img = reader
        .with_guessed_format()
        .map_err(|e| img_err(format!("cannot read: {e}")))?
        .decode()
        .map_err(|e| img_err(format!("cannot decode: {e}")))?
        .into_rgb8();
    if img.width() == 0 || img.height() == 0 {
        return Err(img_err("empty image".into()));
    }
    Ok((img.width(), img.height(), img.into_raw()))
}

/// Encode RGB8 as PNG (deterministic bytes for the same pixels). Fast
/// deflate with the `Sub` filter: 4× faster than the adaptive filter on
/// noisy camera images for 2 % more bytes (measured on generated frames).
pub fn save_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), DatasetError> {
    use image::ImageEncoder;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let err = |reason: String| DatasetError::Image {
        path: path.to_owned(),
        reason,
    };
    let mut buf = Vec::with_capacity(rgb.len() / 2);
    PngEncoder::new_with_quality(&mut buf, CompressionType::Fast, FilterType::Sub)
        .write_image(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| err(format!("cannot encode PNG: {e}")))?;
    std::fs::write(path, &buf).map_err(|e| DatasetError::io(path, e))
}

/// Make `dir/images` (and `dir`), refusing a folder that already holds a
/// dataset.
pub fn create_dataset_dir(dir: &Path) -> Result<PathBuf, DatasetError> {
    for file in [LABELS_CSV, FRAMES_CSV, META_JSON] {
        if dir.join(file).exists() {
            return Err(DatasetError::Exists {
                path: dir.to_owned(),
                file,
            });
        }
    }
    let images = dir.join(IMAGES_DIR);
    std::fs::create_dir_all(&images).map_err(io(&images))?;
    Ok(images)
}

/// Check that `dir` is a folder.
pub fn require_dir(dir: &Path) -> Result<(), DatasetError> {
    if dir.is_dir() {
        Ok(())
    } else {
        Err(DatasetError::Missing {
            path: dir.to_owned(),
            what: "dataset folder",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_round_trip_exactly() {
        let rows = vec![LabelRow {
            file: "images/00000.png".into(),
            corners: [
                [0.1, 0.2],
                [1.0 / 3.0, 0.25],
                [0.7, 0.9],
                [0.123456789012345, 0.5],
            ],
        }];
        let text = labels_to_string(&rows);
        assert_eq!(parse_labels(Path::new("l.csv"), &text).unwrap(), rows);
    }

    #[test]
    fn malformed_label_line_names_the_line() {
        let text = "file,x1,y1,x2,y2,x3,y3,x4,y4\nimages/0.png,1,2,3,4,5,6,7,8\nimages/1.png,1,2,x,4,5,6,7,8\n";
        let e = parse_labels(Path::new("l.csv"), text)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("l.csv:3:"), "{e}");
        assert!(e.contains("x2"), "{e}");
        let e = parse_labels(Path::new("l.csv"), "file,a\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("l.csv:1:"), "{e}");
        let e = parse_labels(
            Path::new("l.csv"),
            "file,x1,y1,x2,y2,x3,y3,x4,y4\na.png,1\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("l.csv:2:") && e.contains("9 fields"), "{e}");
    }

    #[test]
    fn frames_round_trip_with_extras() {
        let t = FramesTable {
            extra_columns: vec!["condition".into(), "visible1".into()],
            rows: vec![FrameRow {
                file: "images/00001.png".into(),
                trajectory: 7,
                q: [0.1, -0.2, 0.3, 1.5],
                scene_seed: u64::MAX,
                source: "images/00001.png".into(),
                extra: vec!["clean".into(), "1".into()],
            }],
        };
        let text = frames_to_string(&t);
        assert_eq!(parse_frames(Path::new("f.csv"), &text).unwrap(), t);
    }
}
