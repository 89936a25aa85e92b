//! Shared helpers of the ONNX detector tests: the library path, the tiny
//! models of tests/data/models (train/make_test_models.py) and a Rust
//! reference of the grid models' computation.
//!
//! The onnxruntime wheel is part of scripts/setup, so a missing library is a
//! test failure, not a skip.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use ibvsd::camera::Frame;
use ibvsd::detect::onnx::{OnnxConfig, Preprocess};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn model(name: &str) -> PathBuf {
    root()
        .join("tests/data/models")
        .join(format!("{name}.onnx"))
}

/// The ONNX Runtime library: ORT_DYLIB_PATH if set, else `scripts/find-ort`.
pub fn library() -> PathBuf {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    let out = std::process::Command::new(root().join("scripts/find-ort"))
        .output()
        .expect("cannot run scripts/find-ort");
    assert!(
        out.status.success(),
        "ONNX Runtime not installed (run scripts/setup): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

pub fn config(name: &str) -> OnnxConfig {
    OnnxConfig {
        model: model(name),
        library: Some(library()),
        threads: 1,
        use_cuda: false,
    }
}

/// A random RGB frame (fixed seed).
pub fn random_frame(w: u32, h: u32, seed: u64) -> Frame {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut f = Frame::new(w, h);
    // Smooth-ish structure plus noise so grid cells differ.
    for y in 0..h {
        for x in 0..w {
            let i = 3 * (y * w + x) as usize;
            f.rgb[i] = ((x * 255) / w) as u8 ^ rng.random_range(0..32u8);
            f.rgb[i + 1] = ((y * 255) / h) as u8 ^ rng.random_range(0..32u8);
            f.rgb[i + 2] = rng.random::<u8>();
        }
    }
    f
}

/// Weights of the grid models (tests/data/models/kp_grid_reference.json).
pub struct GridReference {
    pub grid: usize,
    pub height: usize,
    pub width: usize,
    pub w: Vec<Vec<f64>>,
    pub b: Vec<f64>,
    pub ws: Vec<Vec<f64>>,
    pub bs_valid: Vec<f64>,
    pub bs_lowscore: Vec<f64>,
}

impl GridReference {
    pub fn load() -> Self {
        let path = root().join("tests/data/models/kp_grid_reference.json");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let vec1 = |k: &str| -> Vec<f64> {
            v[k].as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        };
        let vec2 = |k: &str| -> Vec<Vec<f64>> {
            v[k].as_array()
                .unwrap()
                .iter()
                .map(|r| {
                    r.as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap())
                        .collect()
                })
                .collect()
        };
        GridReference {
            grid: v["grid"].as_u64().unwrap() as usize,
            height: v["height"].as_u64().unwrap() as usize,
            width: v["width"].as_u64().unwrap() as usize,
            w: vec2("W"),
            b: vec1("B"),
            ws: vec2("WS"),
            bs_valid: vec1("BS_valid"),
            bs_lowscore: vec1("BS_lowscore"),
        }
    }

    /// Grid features f[c*G*G + gy*G + gx]: the mean normalised value of
    /// channel c over a cell. The frame must be an integer multiple of the
    /// model size, so the area resize + AveragePool equals a plain block
    /// mean over the frame.
    pub fn features(&self, frame: &Frame, pre: &Preprocess) -> Vec<f64> {
        let (fw, fh) = (frame.width as usize, frame.height as usize);
        assert!(
            fw % self.width == 0 && fh % self.height == 0 && fw / self.width == fh / self.height
        );
        let g = self.grid;
        let (cw, ch) = (fw / g, fh / g);
        let mut f = vec![0.0; 3 * g * g];
        for c in 0..3 {
            for gy in 0..g {
                for gx in 0..g {
                    let mut sum = 0.0;
                    for y in gy * ch..(gy + 1) * ch {
                        for x in gx * cw..(gx + 1) * cw {
                            sum += f64::from(frame.rgb[3 * (y * fw + x) + c]);
                        }
                    }
                    let mean = sum / (cw * ch) as f64;
                    f[c * g * g + gy * g + gx] = (mean * f64::from(pre.scale)
                        - f64::from(pre.mean[c]))
                        / f64::from(pre.std[c]);
                }
            }
        }
        f
    }

    pub fn corners(&self, f: &[f64]) -> [f64; 8] {
        std::array::from_fn(|j| {
            self.b[j]
                + f.iter()
                    .zip(&self.w)
                    .map(|(x, row)| x * row[j])
                    .sum::<f64>()
        })
    }

    pub fn scores(&self, f: &[f64], bias: &[f64]) -> [f64; 4] {
        std::array::from_fn(|j| {
            let z = bias[j]
                + f.iter()
                    .zip(&self.ws)
                    .map(|(x, row)| x * row[j])
                    .sum::<f64>();
            1.0 / (1.0 + (-z).exp())
        })
    }
}

pub fn imagenet() -> Preprocess {
    Preprocess {
        scale: 1.0 / 255.0,
        mean: [0.485, 0.456, 0.406],
        std: [0.229, 0.224, 0.225],
    }
}

pub fn assert_close(got: &[f32], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (f64::from(*g) - w).abs() <= tol,
            "{what}[{i}]: got {g}, want {w} (|diff| {} > {tol})",
            (f64::from(*g) - w).abs()
        );
    }
}

pub fn error_text<T: std::fmt::Debug>(r: Result<T, ibvsd::detect::DetectError>) -> String {
    match r {
        Ok(v) => panic!("expected an error, got Ok({v:?})"),
        Err(e) => e.to_string(),
    }
}

pub fn file_name(p: &Path) -> String {
    p.file_name().unwrap().to_string_lossy().into_owned()
}
