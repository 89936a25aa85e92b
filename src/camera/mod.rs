//! Camera sources behind one trait: V4L2 (the ZED mini), the simulator's
//! renderer, and replay of recorded frames; beside them the wrappers that
//! stand in for a source ([`stamp`]: stamps without pixels, for the truth
//! detector) or spoil one ([`faulty`]: the fault campaign's injector).
//!
//! A source fills a caller-owned [`Frame`] so the vision thread allocates
//! its buffers once and reuses them every frame.

use std::time::Duration;

/// An 8-bit RGB image, row-major, tightly packed (stride = 3 × width).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGB bytes, `3 * width * height` of them.
    pub rgb: Vec<u8>,
    /// Monotonic capture (exposure) time on the shared clock.
    pub stamp: Duration,
    /// Frame sequence number from the source.
    pub seq: u64,
}

impl Frame {
    /// A black frame of the given size.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            rgb: vec![0; 3 * width as usize * height as usize],
            stamp: Duration::ZERO,
            seq: 0,
        }
    }

    /// Resize the buffer in place (allocates only when it grows).
    pub fn reshape(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        self.rgb.resize(3 * width as usize * height as usize, 0);
    }
}

/// Why a camera could not deliver a frame.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The device or folder could not be opened.
    #[error("camera {source_name}: cannot open: {reason}")]
    Open {
        /// Device path or source name.
        source_name: String,
        /// What went wrong.
        reason: String,
    },
    /// No frame arrived within the configured timeout.
    #[error("camera {source_name}: no frame within {timeout:?}")]
    Timeout {
        /// Device path or source name.
        source_name: String,
        /// The timeout that passed.
        timeout: Duration,
    },
    /// A frame arrived but could not be decoded or has the wrong size.
    #[error("camera {source_name}: bad frame: {reason}")]
    BadFrame {
        /// Device path or source name.
        source_name: String,
        /// What was wrong with it.
        reason: String,
    },
    /// The source ended (replay without looping).
    #[error("camera {source_name}: end of stream")]
    EndOfStream {
        /// Source name.
        source_name: String,
    },
}

/// A source of timestamped RGB frames.
pub trait Camera: Send {
    /// Block until the next frame and write it into `frame` (resizing it if
    /// needed). The stamp is the capture time on the shared clock.
    fn grab(&mut self, frame: &mut Frame) -> Result<(), CameraError>;

    /// Size of the frames this source delivers.
    fn size(&self) -> [u32; 2];

    /// Human-readable name for logs and errors.
    fn name(&self) -> &str;
}

/// Opens a camera again, from scratch, after it failed (the vision
/// pipeline's reopen with back-off).
pub type CameraOpener = Box<dyn FnMut() -> Result<Box<dyn Camera>, CameraError> + Send>;

pub mod convert;
pub mod faulty;
pub mod replay;
pub mod sim;
pub mod stamp;
pub mod v4l2;

pub use faulty::{FaultyCamera, faulty_opener};
pub use stamp::StampCamera;
