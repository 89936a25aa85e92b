//! The paper's CNN keypoint detector, run through ONNX Runtime (`ort` with
//! `load-dynamic`; the library comes from the `onnxruntime==1.31.1` wheel).
//!
//! Everything that can be wrong with a model — names, ranks, shapes, dtypes,
//! metadata — is checked in [`OnnxDetector::load`], so the vision thread
//! never meets a surprise. Per frame the detector resizes and normalises
//! into a preallocated input tensor and reads preallocated output tensors
//! (bound once through an `IoBinding`); it only allocates when the camera
//! resolution changes (the resize tables). Outputs that are NaN/inf, leave
//! the image by more than 5 %, score below the threshold or are not a
//! clockwise convex quadrilateral are reported as "not found" (`Ok(None)`),
//! which makes the controller hold rather than chase garbage.

mod contract;
pub mod resample;
pub mod runtime;

use std::path::{Path, PathBuf};

use ort::AsPointer;
use ort::session::IoBinding;
use ort::session::Session;
use ort::session::builder::SessionBuilder;
use ort::value::Tensor;

pub use self::contract::{CORNER_ORDER, Contract, DEFAULT_SCALE, Layout, Preprocess};
pub use self::runtime::{LibrarySource, RuntimeError, resolve_library, site_packages_dirs};
use super::model_lookup::ModelSource;
use super::{DetectError, Detection, KeypointDetector};
use crate::camera::Frame;
use crate::config::DetectorConfig;
use crate::keypoints::{N_CORNERS, Pixel};

/// Corners may overshoot the image by this much (relative) before the
/// output counts as "not found": a target touching the border still works.
pub const MARGIN: f32 = 0.05;

/// Default minimum per-corner score (models with a `scores` output).
pub const DEFAULT_MIN_SCORE: f32 = 0.5;

/// Detector kind reported by [`KeypointDetector::name`].
pub const NAME: &str = "onnx";

/// What [`OnnxDetector::load`] needs.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxConfig {
    /// The `.onnx` model file.
    pub model: PathBuf,
    /// `libonnxruntime.so`; `None`: `ORT_DYLIB_PATH`, else the pip wheel.
    pub library: Option<PathBuf>,
    /// Intra-op threads; 0 lets ONNX Runtime choose. Inter-op is always 1.
    pub threads: usize,
    /// Try the CUDA execution provider first (needs onnxruntime-gpu); falls
    /// back to the CPU with a warning when it cannot be registered.
    pub use_cuda: bool,
}

impl OnnxConfig {
    /// From the `[detector]` config section: `detector.model`, or when it
    /// is unset the installed or the shipped model (the lookup order of
    /// [`model_lookup`](super::model_lookup)).
    pub fn from_detector_config(cfg: &DetectorConfig) -> Result<Self, DetectError> {
        let (model, source) =
            super::model_lookup::resolve(cfg.model.as_deref()).map_err(|e| DetectError::Load {
                detector: NAME.into(),
                reason: e.to_string(),
            })?;
        if source != ModelSource::Config {
            tracing::info!("detector.model unset: the {source} {}", model.display());
        }
        Ok(OnnxConfig {
            model,
            library: cfg.ort_library.clone(),
            threads: usize::from(cfg.threads),
            use_cuda: cfg.use_cuda,
        })
    }
}

/// The ONNX keypoint detector. Owns its session and all per-frame buffers.
pub struct OnnxDetector {
    model: PathBuf,
    contract: Contract,
    session: Session,
    binding: IoBinding,
    input: Tensor<f32>,
    corners: Tensor<f32>,
    scores: Option<Tensor<f32>>,
    resampler: resample::Resampler,
    min_score: f32,
    cuda: bool,
    rejected: u64,
}

impl std::fmt::Debug for OnnxDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxDetector")
            .field("model", &self.model)
            .field("contract", &self.contract)
            .field("min_score", &self.min_score)
            .field("cuda", &self.cuda)
            .finish_non_exhaustive()
    }
}

fn load_error(model: &Path, reason: impl std::fmt::Display) -> DetectError {
    DetectError::Load {
        detector: format!("onnx model {}", model.display()),
        reason: reason.to_string(),
    }
}

/// A session on the CUDA execution provider when asked for and available
/// (else on the CPU, with a warning), and whether CUDA it is.
fn open_session(
    rt: &runtime::Runtime,
    cfg: &OnnxConfig,
    model: &Path,
) -> Result<(Session, bool), DetectError> {
    Ok(if cfg.use_cuda {
        match builder(rt, cfg.threads, true).and_then(|mut b| commit(&mut b, model)) {
            Ok(s) => {
                tracing::info!(model = %model.display(), "ONNX detector on the CUDA execution provider");
                (s, true)
            }
            Err(e) => {
                tracing::warn!(model = %model.display(), error = %e, "CUDA execution provider unavailable; running on the CPU");
                (
                    commit(
                        &mut builder(rt, cfg.threads, false).map_err(|e| load_error(model, e))?,
                        model,
                    )
                    .map_err(|e| load_error(model, e))?,
                    false,
                )
            }
        }
    } else {
        let mut b = builder(rt, cfg.threads, false).map_err(|e| load_error(model, e))?;
        (
            commit(&mut b, model).map_err(|e| load_error(model, e))?,
            false,
        )
    })
}

/// The model's contract (DESIGN.md "ONNX keypoint model"), checked against
/// its inputs, outputs and `ibvsd.*` metadata; unknown `ibvsd.*` keys and
/// defaulted ones are logged.
fn read_contract(session: &Session, model: &Path) -> Result<Contract, DetectError> {
    let meta = session
        .metadata()
        .map_err(|e| load_error(model, format!("cannot read metadata: {e}")))?;
    let get = |k: &str| meta.custom(k);
    let contract =
        contract::check(session.inputs(), session.outputs(), &get).map_err(|reason| {
            load_error(
                model,
                format!("does not fit the ibvsd model contract: {reason}"),
            )
        })?;
    if let Ok(keys) = meta.custom_keys() {
        for k in keys.iter().filter(|k| k.starts_with("ibvsd.")) {
            if ![
                "ibvsd.layout",
                "ibvsd.scale",
                "ibvsd.mean",
                "ibvsd.std",
                "ibvsd.corner_order",
            ]
            .contains(&k.as_str())
            {
                tracing::warn!(model = %model.display(), key = %k, "unknown ibvsd metadata key ignored");
            }
        }
    }
    drop(meta);
    if !contract.defaulted.is_empty() {
        tracing::info!(
            model = %model.display(),
            defaulted = ?contract.defaulted,
            preprocess = ?contract.preprocess,
            layout = ?contract.layout,
            "model metadata incomplete; defaults used"
        );
    }
    Ok(contract)
}

impl OnnxDetector {
    /// Loads the runtime (once per process), the model, checks the
    /// contract and preallocates every buffer.
    pub fn load(cfg: &OnnxConfig) -> Result<Self, DetectError> {
        let model = cfg.model.clone();
        if !model.is_file() {
            return Err(load_error(&model, "model file does not exist"));
        }
        let rt = runtime::runtime(cfg.library.as_deref()).map_err(|e| load_error(&model, e))?;

        let (session, cuda) = open_session(rt, cfg, &model)?;
        let contract = read_contract(&session, &model)?;
        let (h, w) = (contract.height, contract.width);
        let in_shape: Vec<i64> = match contract.layout {
            Layout::Nchw => vec![1, 3, h as i64, w as i64],
            Layout::Nhwc => vec![1, h as i64, w as i64, 3],
        };
        let out_shape = |name: &str| -> Vec<i64> {
            session
                .outputs()
                .iter()
                .find(|o| o.name() == name)
                .and_then(|o| o.dtype().tensor_shape())
                .map(|s| s.iter().map(|d| if *d < 0 { 1 } else { *d }).collect())
                .unwrap_or_default()
        };
        let alloc = session.allocator();
        let tensor = |shape: Vec<i64>, what: &str| {
            Tensor::<f32>::new(alloc, shape)
                .map_err(|e| load_error(&model, format!("cannot allocate {what}: {e}")))
        };
        let input = tensor(in_shape, "the input tensor")?;
        let mut corners = tensor(out_shape(contract::CORNERS), "the corners output")?;
        let mut scores = if contract.has_scores {
            Some(tensor(out_shape(contract::SCORES), "the scores output")?)
        } else {
            None
        };
        let bind_err = |e: ort::Error| load_error(&model, format!("cannot bind tensors: {e}"));
        let mut binding = session.create_binding().map_err(bind_err)?;
        binding
            .bind_input(contract::INPUT, &input)
            .map_err(bind_err)?;
        binding
            .bind_output(contract::CORNERS, &mut corners)
            .map_err(bind_err)?;
        if let Some(s) = scores.as_mut() {
            binding.bind_output(contract::SCORES, s).map_err(bind_err)?;
        }
        let resampler = resample::Resampler::new(w, h, contract.layout, &contract.preprocess);
        tracing::info!(
            model = %model.display(),
            input = format!("{}x{} {}", w, h, contract.layout),
            scores = contract.has_scores,
            threads = cfg.threads,
            cuda,
            "ONNX keypoint detector loaded"
        );
        Ok(OnnxDetector {
            model,
            contract,
            session,
            binding,
            input,
            corners,
            scores,
            resampler,
            min_score: DEFAULT_MIN_SCORE,
            cuda,
            rejected: 0,
        })
    }

    /// The validated model contract (input size, layout, preprocessing).
    pub fn contract(&self) -> &Contract {
        &self.contract
    }

    /// Minimum per-corner score below which a detection is "not found".
    pub fn set_min_score(&mut self, min_score: f32) {
        self.min_score = min_score;
    }

    /// Whether the CUDA execution provider is in use.
    pub fn uses_cuda(&self) -> bool {
        self.cuda
    }

    /// Outputs rejected as "not found" so far (NaN, outside, low score,
    /// wrong order).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Runs the model on `frame` and returns the raw relative outputs
    /// (corners x1,y1..x4,y4 and scores, 1 when absent), before any
    /// plausibility check. For tests and tools.
    pub fn infer_raw(
        &mut self,
        frame: &Frame,
    ) -> Result<([f32; 8], [f32; N_CORNERS]), DetectError> {
        let (w, h) = (frame.width as usize, frame.height as usize);
        if w == 0 || h == 0 || frame.rgb.len() != 3 * w * h {
            return Err(DetectError::Input {
                detector: NAME.into(),
                reason: format!(
                    "frame {}x{} has {} bytes of RGB, expected {}",
                    frame.width,
                    frame.height,
                    frame.rgb.len(),
                    3 * w * h
                ),
            });
        }
        let infer_err = |e: ort::Error| DetectError::Inference {
            detector: NAME.into(),
            reason: format!("{}: {e}", self.model.display()),
        };
        {
            let (_, data) = self
                .input
                .try_extract_tensor_mut::<f32>()
                .map_err(infer_err)?;
            self.resampler.run(&frame.rgb, w, h, data);
        }
        run_bound(&mut self.session, &self.binding).map_err(|e| DetectError::Inference {
            detector: NAME.into(),
            reason: format!("{}: {e}", self.model.display()),
        })?;
        let mut corners = [0.0f32; 8];
        let (_, c) = self
            .corners
            .try_extract_tensor::<f32>()
            .map_err(infer_err)?;
        corners.copy_from_slice(&c[..8]);
        let mut scores = [1.0f32; N_CORNERS];
        if let Some(t) = &self.scores {
            let (_, s) = t.try_extract_tensor::<f32>().map_err(infer_err)?;
            scores.copy_from_slice(&s[..N_CORNERS]);
        }
        Ok((corners, scores))
    }
}

/// Why a raw output is not a usable detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// A corner or score is NaN or infinite.
    NotFinite,
    /// A corner lies outside [−MARGIN, 1 + MARGIN] (relative).
    Outside,
    /// A score is below the threshold.
    LowScore,
    /// The corners do not form a clockwise convex quadrilateral in the
    /// given order (the contract is TL, TR, BR, BL).
    NotOrdered,
}

/// Checks raw relative outputs and converts them to pixels of a
/// `width` × `height` frame. The model's corner order is kept: it is trained
/// to output TL, TR, BR, BL; an output whose order is not even clockwise is
/// rejected, never re-sorted.
pub fn postprocess(
    rel: &[f32; 8],
    scores: &[f32; N_CORNERS],
    min_score: f32,
    width: u32,
    height: u32,
) -> Result<Detection, Rejection> {
    if rel.iter().chain(scores).any(|v| !v.is_finite()) {
        return Err(Rejection::NotFinite);
    }
    if rel.iter().any(|v| !(-MARGIN..=1.0 + MARGIN).contains(v)) {
        return Err(Rejection::Outside);
    }
    if scores.iter().any(|s| *s < min_score) {
        return Err(Rejection::LowScore);
    }
    let (fw, fh) = (f64::from(width), f64::from(height));
    let corners: [Pixel; N_CORNERS] =
        std::array::from_fn(|i| [f64::from(rel[2 * i]) * fw, f64::from(rel[2 * i + 1]) * fh]);
    // Clockwise on screen (v down) = every turn has a positive cross product.
    for i in 0..N_CORNERS {
        let (a, b, c) = (
            corners[i],
            corners[(i + 1) % N_CORNERS],
            corners[(i + 2) % N_CORNERS],
        );
        let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
        if cross <= 0.0 {
            return Err(Rejection::NotOrdered);
        }
    }
    Ok(Detection {
        corners,
        scores: scores.map(|s| s.clamp(0.0, 1.0)),
    })
}

impl KeypointDetector for OnnxDetector {
    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, DetectError> {
        let (rel, scores) = self.infer_raw(frame)?;
        match postprocess(&rel, &scores, self.min_score, frame.width, frame.height) {
            Ok(d) => Ok(Some(d)),
            Err(why) => {
                self.rejected += 1;
                tracing::debug!(
                    seq = frame.seq,
                    ?why,
                    ?rel,
                    ?scores,
                    "ONNX output rejected: not found"
                );
                Ok(None)
            }
        }
    }

    fn name(&self) -> &str {
        NAME
    }
}

/// A session builder with the thread settings and, if asked, CUDA.
fn builder(rt: &runtime::Runtime, threads: usize, cuda: bool) -> Result<SessionBuilder, String> {
    let e = |e: ort::Error<SessionBuilder>| e.to_string();
    let mut b = Session::builder(&rt.env).map_err(|e| e.to_string())?;
    if threads > 0 {
        b = b.with_intra_threads(threads).map_err(e)?;
    }
    b = b.with_inter_threads(1).map_err(e)?;
    if cuda {
        register_cuda(&mut b)?;
    }
    Ok(b)
}

fn commit(b: &mut SessionBuilder, model: &Path) -> Result<Session, String> {
    b.commit_from_file(model)
        .map_err(|e| format!("ONNX Runtime cannot load the model: {e}"))
}

/// Appends the CUDA execution provider through the C API.
///
/// ort's own `ep::CUDA` needs its `cuda` feature, which the project does not
/// enable (the CPU wheel is the default); the C entry points exist in every
/// ONNX Runtime build and fail cleanly ("CUDA is not enabled") in CPU-only
/// ones, which is what the fallback wants.
fn register_cuda(b: &mut SessionBuilder) -> Result<(), String> {
    let api = ort::api();
    let mut opts: *mut ort::sys::OrtCUDAProviderOptionsV2 = std::ptr::null_mut();
    // SAFETY: out-pointer to a local; on success we own `opts`.
    check_status(unsafe { (api.CreateCUDAProviderOptions)(&mut opts) })?;
    // SAFETY: the session options pointer is live (owned by `b`); `opts` is
    // valid until released just below, and ONNX Runtime copies it.
    let appended = check_status(unsafe {
        (api.SessionOptionsAppendExecutionProvider_CUDA_V2)(b.ptr_mut(), opts)
    });
    // SAFETY: created above, released once.
    unsafe { (api.ReleaseCUDAProviderOptions)(opts) };
    appended
}

/// `Session::run_binding` through the C API, without building ort's
/// `SessionOutputs` (a few heap allocations per call): the outputs are
/// already bound to our preallocated tensors, so there is nothing to return.
fn run_bound(session: &mut Session, binding: &IoBinding) -> Result<(), String> {
    let api = ort::api();
    // SAFETY: both pointers are live for the call (owned by the detector);
    // null run options mean defaults; `&mut Session` keeps the run exclusive
    // (ONNX Runtime's RunWithBinding is not thread-safe per binding).
    check_status(unsafe {
        (api.RunWithBinding)(session.ptr().cast_mut(), std::ptr::null(), binding.ptr())
    })
}

/// `Ok` for a null status, else its message (and the status released).
fn check_status(s: ort::sys::OrtStatusPtr) -> Result<(), String> {
    if s.0.is_null() {
        return Ok(());
    }
    let api = ort::api();
    // SAFETY: a non-null status owns a NUL-terminated message; we copy it,
    // then release the status exactly once.
    let msg = unsafe {
        let m = std::ffi::CStr::from_ptr((api.GetErrorMessage)(s.0))
            .to_string_lossy()
            .into_owned();
        (api.ReleaseStatus)(s.0);
        m
    };
    Err(msg)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SQUARE: [f32; 8] = [0.2, 0.25, 0.8, 0.22, 0.78, 0.8, 0.25, 0.75];

    #[test]
    fn converts_relative_to_pixels_in_order() {
        let d = postprocess(&SQUARE, &[1.0; 4], 0.5, 640, 360).unwrap();
        assert!((d.corners[1][0] - 0.8 * 640.0).abs() < 1e-4);
        assert!((d.corners[1][1] - f64::from(0.22f32) * 360.0).abs() < 1e-4);
    }

    #[test]
    fn rejects_bad_outputs() {
        let mut nan = SQUARE;
        nan[3] = f32::NAN;
        assert_eq!(
            postprocess(&nan, &[1.0; 4], 0.5, 320, 180),
            Err(Rejection::NotFinite)
        );
        let mut out = SQUARE;
        out[0] = -0.06;
        assert_eq!(
            postprocess(&out, &[1.0; 4], 0.5, 320, 180),
            Err(Rejection::Outside)
        );
        out[0] = -0.04; // inside the margin
        assert!(postprocess(&out, &[1.0; 4], 0.5, 320, 180).is_ok());
        assert_eq!(
            postprocess(&SQUARE, &[0.9, 0.4, 0.9, 0.9], 0.5, 320, 180),
            Err(Rejection::LowScore)
        );
        assert_eq!(
            postprocess(&SQUARE, &[0.9, f32::INFINITY, 0.9, 0.9], 0.5, 320, 180),
            Err(Rejection::NotFinite)
        );
        // Counter-clockwise (TL, BL, BR, TR) and a bow-tie (TL, TR, BL, BR).
        let ccw = [0.2, 0.25, 0.25, 0.75, 0.78, 0.8, 0.8, 0.22];
        assert_eq!(
            postprocess(&ccw, &[1.0; 4], 0.5, 320, 180),
            Err(Rejection::NotOrdered)
        );
        let bowtie = [0.2, 0.25, 0.8, 0.22, 0.25, 0.75, 0.78, 0.8];
        assert_eq!(
            postprocess(&bowtie, &[1.0; 4], 0.5, 320, 180),
            Err(Rejection::NotOrdered)
        );
    }

    #[test]
    fn keeps_a_cyclic_shift_rather_than_resorting() {
        // TR, BR, BL, TL is still clockwise: kept as the model gave it.
        let shifted = [0.8, 0.22, 0.78, 0.8, 0.25, 0.75, 0.2, 0.25];
        let d = postprocess(&shifted, &[1.0; 4], 0.5, 100, 100).unwrap();
        assert!((d.corners[0][0] - 80.0).abs() < 1e-4);
    }
}
