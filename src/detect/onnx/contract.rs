//! The model contract of DESIGN.md "ONNX keypoint model", checked once at
//! load so a wrong export fails with a message instead of mid-servo.
//!
//! Input `image` float32 [1,3,H,W] (NCHW) or [1,H,W,3] (NHWC), fixed H and
//! W; output `corners` float32 [1,8]; optional output `scores` float32 [1,4];
//! preprocessing and corner order in the model's metadata_props.

use ort::value::{Outlet, TensorElementType, ValueType};

/// Name of the model input.
pub const INPUT: &str = "image";
/// Name of the corners output.
pub const CORNERS: &str = "corners";
/// Name of the optional scores output.
pub const SCORES: &str = "scores";
/// The only corner order the daemon accepts (DESIGN.md "Corners").
pub const CORNER_ORDER: &str = "TL,TR,BR,BL";

/// Default preprocessing when the metadata says nothing: 8-bit values to
/// [0, 1], no mean/std normalisation.
pub const DEFAULT_SCALE: f32 = 1.0 / 255.0;

/// Memory layout of the input tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// [1, 3, H, W]: planes of R, G, B.
    Nchw,
    /// [1, H, W, 3]: interleaved RGB.
    Nhwc,
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Layout::Nchw => "NCHW",
            Layout::Nhwc => "NHWC",
        })
    }
}

/// Per-channel affine preprocessing: `x = (p · scale − mean[c]) / std[c]`
/// for an 8-bit RGB value `p`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preprocess {
    /// Multiplier applied to the 0..=255 value first.
    pub scale: f32,
    /// Per-channel mean (R, G, B), subtracted after scaling.
    pub mean: [f32; 3],
    /// Per-channel standard deviation (R, G, B), divided by last.
    pub std: [f32; 3],
}

impl Default for Preprocess {
    fn default() -> Self {
        Preprocess {
            scale: DEFAULT_SCALE,
            mean: [0.0; 3],
            std: [1.0; 3],
        }
    }
}

impl Preprocess {
    /// The per-channel gain and offset so that `x = p · gain[c] + offset[c]`.
    pub fn affine(&self) -> ([f32; 3], [f32; 3]) {
        let gain = std::array::from_fn(|c| self.scale / self.std[c]);
        let offset = std::array::from_fn(|c| -self.mean[c] / self.std[c]);
        (gain, offset)
    }
}

/// What the model declares, after validation.
#[derive(Debug, Clone, PartialEq)]
pub struct Contract {
    /// Input layout.
    pub layout: Layout,
    /// Input height the image is resized to.
    pub height: usize,
    /// Input width the image is resized to.
    pub width: usize,
    /// Preprocessing from the metadata (or defaults).
    pub preprocess: Preprocess,
    /// Whether the model has a `scores` output.
    pub has_scores: bool,
    /// Metadata keys that were absent and fell back to defaults (for the log).
    pub defaulted: Vec<&'static str>,
}

/// Reads the `ibvsd.*` metadata values the contract uses.
pub trait MetadataSource {
    /// The value of a custom metadata key, if present.
    fn get(&self, key: &str) -> Option<String>;
}

impl<F: Fn(&str) -> Option<String>> MetadataSource for F {
    fn get(&self, key: &str) -> Option<String> {
        self(key)
    }
}

/// Checks the model's inputs, outputs and metadata; `Err` says what does not
/// fit the contract (the caller adds the model path).
pub fn check(
    inputs: &[Outlet],
    outputs: &[Outlet],
    meta: &dyn MetadataSource,
) -> Result<Contract, String> {
    let dims = input_dims(inputs)?;
    let mut defaulted = Vec::new();
    let (layout, h, w) = input_layout(&dims, meta, &mut defaulted)?;
    let corners = outputs
        .iter()
        .find(|o| o.name() == CORNERS)
        .ok_or_else(|| format!("no output `{CORNERS}` (outputs: {})", names(outputs)))?;
    check_output(corners, CORNERS, 8)?;
    let has_scores = match outputs.iter().find(|o| o.name() == SCORES) {
        Some(s) => {
            check_output(s, SCORES, 4)?;
            true
        }
        None => false,
    };
    let preprocess = preprocess_meta(meta, &mut defaulted)?;
    Ok(Contract {
        layout,
        height: h,
        width: w,
        preprocess,
        has_scores,
        defaulted,
    })
}

/// The outlets' names, comma-separated (for error messages).
fn names(o: &[Outlet]) -> String {
    o.iter()
        .map(|x| x.name().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The dims of the one input `image`: rank 4, batch 1 (or dynamic).
fn input_dims(inputs: &[Outlet]) -> Result<Vec<i64>, String> {
    let input = match inputs {
        [one] if one.name() == INPUT => one,
        [one] => {
            return Err(format!(
                "the input is named `{}`, the contract needs `{INPUT}`",
                one.name()
            ));
        }
        _ => {
            return Err(format!(
                "the model has {} inputs ({}), the contract needs exactly one, `{INPUT}`",
                inputs.len(),
                names(inputs)
            ));
        }
    };
    let dims = tensor_dims(input.dtype(), INPUT)?;
    if dims.len() != 4 {
        return Err(format!(
            "input `{INPUT}` has rank {} (shape {dims:?}), the contract needs rank 4: [1,3,H,W] or [1,H,W,3]",
            dims.len()
        ));
    }
    if !(dims[0] == 1 || dims[0] == -1) {
        return Err(format!(
            "input `{INPUT}` has batch {} (shape {dims:?}), the contract needs 1",
            dims[0]
        ));
    }
    Ok(dims)
}

/// The input's layout (`ibvsd.layout`, or guessed from where the 3 RGB
/// channels are, which is then listed in `defaulted`) and its fixed
/// height and width.
fn input_layout(
    dims: &[i64],
    meta: &dyn MetadataSource,
    defaulted: &mut Vec<&'static str>,
) -> Result<(Layout, usize, usize), String> {
    let meta_layout = match meta.get("ibvsd.layout") {
        None => None,
        Some(v) => match v.trim().to_ascii_uppercase().as_str() {
            "NCHW" => Some(Layout::Nchw),
            "NHWC" => Some(Layout::Nhwc),
            _ => {
                return Err(format!(
                    "metadata ibvsd.layout = {v:?}: expected NCHW or NHWC"
                ));
            }
        },
    };
    let layout = match meta_layout {
        Some(l) => l,
        None => {
            defaulted.push("ibvsd.layout");
            if dims[1] == 3 {
                Layout::Nchw
            } else if dims[3] == 3 {
                Layout::Nhwc
            } else {
                return Err(format!(
                    "input `{INPUT}` has shape {dims:?}: no dimension of 3 RGB channels at position 1 (NCHW) or 3 (NHWC)"
                ));
            }
        }
    };
    let (c, h, w) = match layout {
        Layout::Nchw => (dims[1], dims[2], dims[3]),
        Layout::Nhwc => (dims[3], dims[1], dims[2]),
    };
    if c != 3 {
        return Err(format!(
            "input `{INPUT}` has shape {dims:?}: {layout} needs 3 (RGB) channels, found {c}"
        ));
    }
    if h <= 0 || w <= 0 {
        return Err(format!(
            "input `{INPUT}` has shape {dims:?}: height and width must be fixed (export with a static size)"
        ));
    }
    Ok((layout, h as usize, w as usize))
}

/// The preprocessing and corner order of the `ibvsd.*` metadata; each key
/// that is absent keeps its default and is listed in `defaulted`.
fn preprocess_meta(
    meta: &dyn MetadataSource,
    defaulted: &mut Vec<&'static str>,
) -> Result<Preprocess, String> {
    let mut preprocess = Preprocess::default();
    match meta.get("ibvsd.scale") {
        Some(v) => {
            let s = parse_floats::<1>("ibvsd.scale", &v)?[0];
            if s <= 0.0 {
                return Err(format!("metadata ibvsd.scale = {v:?}: must be > 0"));
            }
            preprocess.scale = s;
        }
        None => defaulted.push("ibvsd.scale"),
    }
    match meta.get("ibvsd.mean") {
        Some(v) => preprocess.mean = parse_floats::<3>("ibvsd.mean", &v)?,
        None => defaulted.push("ibvsd.mean"),
    }
    match meta.get("ibvsd.std") {
        Some(v) => {
            let s = parse_floats::<3>("ibvsd.std", &v)?;
            if s.iter().any(|x| *x <= 0.0) {
                return Err(format!(
                    "metadata ibvsd.std = {v:?}: every value must be > 0"
                ));
            }
            preprocess.std = s;
        }
        None => defaulted.push("ibvsd.std"),
    }
    match meta.get("ibvsd.corner_order") {
        Some(v) => {
            let norm: String = v
                .chars()
                .filter(|c| !c.is_whitespace())
                .collect::<String>()
                .to_ascii_uppercase();
            if norm != CORNER_ORDER {
                return Err(format!(
                    "metadata ibvsd.corner_order = {v:?}: ibvsd accepts only {CORNER_ORDER} (DESIGN.md \"Corners\")"
                ));
            }
        }
        None => defaulted.push("ibvsd.corner_order"),
    }
    Ok(preprocess)
}

/// The dims of a float32 tensor outlet, or what is wrong with it.
fn tensor_dims(t: &ValueType, name: &str) -> Result<Vec<i64>, String> {
    match t {
        ValueType::Tensor { ty, shape, .. } => {
            if *ty != TensorElementType::Float32 {
                return Err(format!(
                    "`{name}` has element type {ty:?}, the contract needs float32"
                ));
            }
            Ok(shape.iter().copied().collect())
        }
        other => Err(format!("`{name}` is not a tensor ({other:?})")),
    }
}

/// An output must be float32 with `n` elements as [1, n] (batch may be
/// dynamic) or [n].
fn check_output(o: &Outlet, name: &str, n: i64) -> Result<(), String> {
    let dims = tensor_dims(o.dtype(), name)?;
    let ok = match dims.as_slice() {
        [b, k] => (*b == 1 || *b == -1) && *k == n,
        [k] => *k == n,
        _ => false,
    };
    if ok {
        Ok(())
    } else {
        Err(format!(
            "output `{name}` has shape {dims:?}, the contract needs [1,{n}]"
        ))
    }
}

/// Parses exactly `N` comma-separated finite floats.
pub fn parse_floats<const N: usize>(key: &str, v: &str) -> Result<[f32; N], String> {
    let parts: Vec<&str> = v.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!(
            "metadata {key} = {v:?}: expected {N} comma-separated number{}, found {}",
            if N == 1 { "" } else { "s" },
            parts.len()
        ));
    }
    let mut out = [0.0f32; N];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f32>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("metadata {key} = {v:?}: {p:?} is not a finite number"))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_floats() {
        assert_eq!(parse_floats::<3>("k", "0.5, 1,2").unwrap(), [0.5, 1.0, 2.0]);
        assert!(
            parse_floats::<3>("k", "0.5,1")
                .unwrap_err()
                .contains("expected 3")
        );
        assert!(
            parse_floats::<1>("k", "nan")
                .unwrap_err()
                .contains("not a finite")
        );
        assert!(
            parse_floats::<1>("k", "abc")
                .unwrap_err()
                .contains("\"abc\"")
        );
    }

    #[test]
    fn affine_matches_formula() {
        let p = Preprocess {
            scale: 0.5,
            mean: [1.0, 2.0, 3.0],
            std: [2.0, 4.0, 0.5],
        };
        let (g, o) = p.affine();
        for c in 0..3 {
            let x = 100.0f32;
            let want = (x * p.scale - p.mean[c]) / p.std[c];
            assert!((x * g[c] + o[c] - want).abs() < 1e-4);
        }
    }
}
