//! A fault-injecting wrapper around any detector, for the fault campaign
//! (tests/it/fault/) and the soak run: [`DetectorFaults`] makes the
//! detector fail, or swaps in another one (a broken ONNX model) mid-run.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use super::{DetectError, Detection, KeypointDetector};
use crate::camera::Frame;

/// Fault hook of a [`FaultyDetector`]: cheap to clone, usable from any
/// thread.
#[derive(Clone, Default)]
pub struct DetectorFaults {
    fail: Arc<AtomicBool>,
    replacement: Arc<Mutex<Option<Box<dyn KeypointDetector>>>>,
}

impl std::fmt::Debug for DetectorFaults {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DetectorFaults")
            .field("fail", &self.fail.load(Ordering::Relaxed))
            .finish_non_exhaustive()
    }
}

impl DetectorFaults {
    /// A healthy hook.
    pub fn new() -> Self {
        Self::default()
    }

    /// While set, every detection is an inference error.
    pub fn set_failing(&self, fail: bool) {
        self.fail.store(fail, Ordering::Release);
    }

    /// From the next frame on, detect with `detector` instead (e.g. an
    /// ONNX model that outputs NaN).
    pub fn replace_with(&self, detector: Box<dyn KeypointDetector>) {
        if let Ok(mut slot) = self.replacement.lock() {
            *slot = Some(detector);
        }
    }
}

/// A detector that fails or is replaced as its [`DetectorFaults`] says.
pub struct FaultyDetector {
    inner: Box<dyn KeypointDetector>,
    faults: DetectorFaults,
}

impl std::fmt::Debug for FaultyDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaultyDetector")
            .field("inner", &self.inner.name())
            .finish_non_exhaustive()
    }
}

impl FaultyDetector {
    /// Wrap `inner`.
    pub fn new(inner: Box<dyn KeypointDetector>, faults: DetectorFaults) -> Self {
        Self { inner, faults }
    }
}

impl KeypointDetector for FaultyDetector {
    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, DetectError> {
        if let Ok(mut slot) = self.faults.replacement.try_lock()
            && let Some(d) = slot.take()
        {
            tracing::info!("detector replaced: {} -> {}", self.inner.name(), d.name());
            self.inner = d;
        }
        if self.faults.fail.load(Ordering::Acquire) {
            return Err(DetectError::Inference {
                detector: self.inner.name().to_owned(),
                reason: "injected failure".into(),
            });
        }
        self.inner.detect(frame)
    }

    fn name(&self) -> &str {
        self.inner.name()
    }
}
