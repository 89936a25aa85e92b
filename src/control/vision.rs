//! The vision side: camera → detector → corner correspondence → mailbox.
//!
//! One [`VisionPipeline::run_once`] grabs a frame into a buffer allocated at
//! start, runs the detector, relabels the corners by the cyclic shift that
//! best matches the previous estimate ([`match_cyclic`]: a corner crossing
//! the image diagonal keeps its identity) and publishes [`Keypoints`]
//! stamped with the *capture* time into the triple-buffer mailbox. Nothing
//! is shared with the control thread but that mailbox and one atomic word
//! of fault flags, so no lock is ever held across camera or inference I/O.
//!
//! Real time: [`spawn`] runs it on its own (normal-priority) thread. Lockstep:
//! the control loop calls `run_once` itself every `sim.render_every` cycles.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::thread::JoinHandle;
use std::time::Instant;

use crate::camera::{Camera, CameraError, Frame};
use crate::detect::KeypointDetector;
use crate::ibvs::match_cyclic;
use crate::keypoints::{Keypoints, N_CORNERS, Pixel};
use crate::mailbox::MailboxWriter;
use crate::telemetry::fault;

/// Vision fault flags ([`fault::CAMERA`], [`fault::DETECTOR`]) as of the
/// latest frame, shared with the control thread.
#[derive(Debug, Clone, Default)]
pub struct VisionFlags(Arc<AtomicU32>);

impl VisionFlags {
    /// Current flags.
    pub fn get(&self) -> u32 {
        self.0.load(Ordering::Relaxed)
    }

    fn set(&self, flags: u32) {
        self.0.store(flags, Ordering::Relaxed);
    }
}

/// Camera, detector and the mailbox's writing end.
pub struct VisionPipeline {
    camera: Box<dyn Camera>,
    detector: Box<dyn KeypointDetector>,
    out: MailboxWriter<Option<Keypoints>>,
    frame: Frame,
    previous: Option<[Pixel; N_CORNERS]>,
    flags: VisionFlags,
    /// Extra CPU work per frame (busy loop), to load the machine like a CNN
    /// would (`bench-loop --vision-load-ms`).
    busy: std::time::Duration,
    frames: u64,
}

impl std::fmt::Debug for VisionPipeline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VisionPipeline")
            .field("camera", &self.camera.name())
            .field("detector", &self.detector.name())
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl VisionPipeline {
    /// A pipeline writing into `out`.
    pub fn new(
        camera: Box<dyn Camera>,
        detector: Box<dyn KeypointDetector>,
        out: MailboxWriter<Option<Keypoints>>,
    ) -> Self {
        let [w, h] = camera.size();
        Self {
            camera,
            detector,
            out,
            frame: Frame::new(w, h),
            previous: None,
            flags: VisionFlags::default(),
            busy: std::time::Duration::ZERO,
            frames: 0,
        }
    }

    /// Spin this long per frame after detection (benchmark load).
    pub fn set_busy_work(&mut self, busy: std::time::Duration) {
        self.busy = busy;
    }

    /// The shared fault flags.
    pub fn flags(&self) -> VisionFlags {
        self.flags.clone()
    }

    /// Frames processed.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// One frame: grab, detect, match, publish. Returns false when the
    /// camera has ended (replay without loop).
    pub fn run_once(&mut self) -> bool {
        match self.camera.grab(&mut self.frame) {
            Ok(()) => {}
            Err(CameraError::EndOfStream { .. }) => {
                self.flags.set(fault::CAMERA);
                return false;
            }
            Err(e) => {
                tracing::warn!("{e}");
                self.flags.set(fault::CAMERA);
                return true;
            }
        }
        self.frames += 1;
        let t0 = Instant::now();
        let det = self.detector.detect(&self.frame);
        let inference = t0.elapsed();
        if !self.busy.is_zero() {
            while t0.elapsed() < inference + self.busy {
                std::hint::spin_loop();
            }
        }
        match det {
            Ok(Some(d)) => {
                self.flags.set(0);
                let corners = match &self.previous {
                    Some(prev) => match_cyclic(prev, &d.corners).0,
                    None => d.corners,
                };
                self.previous = Some(corners);
                self.out.publish(Some(Keypoints {
                    frame_seq: self.frame.seq,
                    stamp: self.frame.stamp,
                    // A pixel-less frame (truth detector): the camera's size.
                    image_size: if self.frame.width == 0 {
                        self.camera.size()
                    } else {
                        [self.frame.width, self.frame.height]
                    },
                    corners,
                    scores: d.scores,
                    inference,
                }));
            }
            // Not in view: publish nothing; the control side sees the
            // features age and holds after the timeout.
            Ok(None) => self.flags.set(0),
            Err(e) => {
                tracing::warn!("{e}");
                self.flags.set(fault::DETECTOR);
            }
        }
        true
    }
}

/// A vision thread and its stop switch.
#[derive(Debug)]
pub struct VisionThread {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<VisionPipeline>>,
}

/// Run the pipeline on its own thread until [`VisionThread::stop`].
pub fn spawn(mut pipeline: VisionPipeline) -> std::io::Result<VisionThread> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let handle = std::thread::Builder::new()
        .name("vision".into())
        .spawn(move || {
            while !s.load(Ordering::Acquire) && pipeline.run_once() {}
            pipeline
        })?;
    Ok(VisionThread {
        stop,
        handle: Some(handle),
    })
}

impl VisionThread {
    /// Ask the thread to stop and wait for it (it finishes its frame).
    pub fn stop(mut self) -> Option<VisionPipeline> {
        self.stop.store(true, Ordering::Release);
        self.handle.take().and_then(|h| h.join().ok())
    }
}

impl Drop for VisionThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
