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
//!
//! Faults: a camera error or a frame of the wrong size sets
//! [`fault::CAMERA`], a detector error [`fault::DETECTOR`]; the control loop
//! holds while either is set. A camera that keeps failing (stalled, gone) is
//! closed and, with [`VisionPipeline::set_reopen`], reopened with
//! exponential back-off on the shared clock, so lockstep runs see the same
//! attempts at the same simulated instants as a real-time run would.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::camera::{Camera, CameraError, CameraOpener, Frame};
use crate::clock::Clock;
use crate::detect::KeypointDetector;
use crate::ibvs::match_cyclic;
use crate::keypoints::{Keypoints, N_CORNERS, Pixel};
use crate::mailbox::MailboxWriter;
use crate::telemetry::fault;

/// Vision fault flags ([`fault::CAMERA`], [`fault::DETECTOR`]) as of the
/// latest frame, shared with the control thread, and counters of what went
/// wrong so far (for tests and the soak report).
#[derive(Debug, Clone, Default)]
pub struct VisionFlags(Arc<VisionShared>);

#[derive(Debug, Default)]
struct VisionShared {
    flags: AtomicU32,
    camera_errors: AtomicU64,
    detector_errors: AtomicU64,
    reopens: AtomicU64,
    reopen_failures: AtomicU64,
}

impl VisionFlags {
    /// Current flags.
    pub fn get(&self) -> u32 {
        self.0.flags.load(Ordering::Relaxed)
    }

    /// Failed grabs and rejected (wrong-size) frames so far.
    pub fn camera_errors(&self) -> u64 {
        self.0.camera_errors.load(Ordering::Relaxed)
    }

    /// Detector errors so far (not "target not found").
    pub fn detector_errors(&self) -> u64 {
        self.0.detector_errors.load(Ordering::Relaxed)
    }

    /// Successful camera reopens so far.
    pub fn reopens(&self) -> u64 {
        self.0.reopens.load(Ordering::Relaxed)
    }

    /// Failed reopen attempts so far.
    pub fn reopen_failures(&self) -> u64 {
        self.0.reopen_failures.load(Ordering::Relaxed)
    }

    fn set(&self, flags: u32) {
        self.0.flags.store(flags, Ordering::Relaxed);
    }

    fn count(counter: &AtomicU64) {
        counter.fetch_add(1, Ordering::Relaxed);
    }
}

/// How a failing camera is reopened ([`VisionPipeline::set_reopen`]).
pub struct Reopen {
    /// Opens a fresh camera of the same source.
    pub open: CameraOpener,
    /// The shared clock (stepped in lockstep): back-off is measured on it.
    pub clock: Arc<dyn Clock>,
    /// Wait before the first attempt after closing; doubled after each
    /// failed attempt (and each close without a good frame in between),
    /// back to this after a good frame.
    pub backoff: Duration,
    /// Longest wait between attempts.
    pub backoff_max: Duration,
    /// Consecutive grab failures after which the camera is closed.
    pub after_errors: u32,
}

impl std::fmt::Debug for Reopen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reopen")
            .field("backoff", &self.backoff)
            .field("backoff_max", &self.backoff_max)
            .field("after_errors", &self.after_errors)
            .finish_non_exhaustive()
    }
}

/// Longest single sleep of the real-time vision thread while it waits to
/// reopen the camera, so a stop request is seen promptly.
const REOPEN_POLL: Duration = Duration::from_millis(50);

#[derive(Debug)]
struct ReopenState {
    cfg: Reopen,
    /// Current back-off.
    wait: Duration,
    /// When the next attempt is due (the camera is closed).
    next_attempt: Duration,
}

/// Camera, detector and the mailbox's writing end.
pub struct VisionPipeline {
    /// None while closed after failures, waiting to be reopened.
    camera: Option<Box<dyn Camera>>,
    /// The size frames must have (the camera's at start); 0×0 frames
    /// (pixel-less stamp sources) are exempt.
    expected_size: [u32; 2],
    consecutive_errors: u32,
    reopen: Option<ReopenState>,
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
            .field("camera", &self.camera.as_ref().map(|c| c.name().to_owned()))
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
            camera: Some(camera),
            expected_size: [w, h],
            consecutive_errors: 0,
            reopen: None,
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

    /// Reopen the camera with back-off after `reopen.after_errors`
    /// consecutive failures (without this, a failing camera is retried
    /// as it is, every frame).
    pub fn set_reopen(&mut self, reopen: Reopen) {
        self.reopen = Some(ReopenState {
            wait: reopen.backoff,
            next_attempt: Duration::ZERO,
            cfg: reopen,
        });
    }

    /// The camera is closed, waiting to be reopened.
    pub fn camera_closed(&self) -> bool {
        self.camera.is_none()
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
        let Some(camera) = self.camera.as_mut() else {
            self.try_reopen();
            return true;
        };
        match camera.grab(&mut self.frame) {
            Ok(()) => {}
            Err(CameraError::EndOfStream { .. }) => {
                self.flags.set(fault::CAMERA);
                return false;
            }
            Err(e) => {
                self.camera_failed(&e);
                return true;
            }
        }
        let [ew, eh] = self.expected_size;
        let (w, h) = (self.frame.width, self.frame.height);
        if w != 0 && [w, h] != self.expected_size {
            let e = CameraError::BadFrame {
                source_name: camera.name().to_owned(),
                reason: format!("frame is {w}x{h}, expected {ew}x{eh}"),
            };
            self.camera_failed(&e);
            return true;
        }
        if w != 0
            && let Some(d) = noise_level(&self.frame)
            && d > NOISE_MEAN_ABS_DIFF
        {
            let e = CameraError::BadFrame {
                source_name: camera.name().to_owned(),
                reason: format!(
                    "frame looks like noise (mean |difference| of neighbouring pixels {d:.0} \
                     of 255): a corrupted transfer, not an image"
                ),
            };
            self.camera_failed(&e);
            return true;
        }
        if self.consecutive_errors > 0 {
            tracing::info!(
                "camera delivers again after {} failed grabs",
                self.consecutive_errors
            );
        }
        self.consecutive_errors = 0;
        // A good frame: the next failure streak starts from the shortest wait.
        if let Some(r) = &mut self.reopen {
            r.wait = r.cfg.backoff;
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
                        self.expected_size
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
                VisionFlags::count(&self.flags.0.detector_errors);
                self.flags.set(fault::DETECTOR);
            }
        }
        true
    }

    /// A failed grab or a rejected frame: flag it, and close the camera
    /// after enough of them in a row (when reopening is configured).
    fn camera_failed(&mut self, e: &CameraError) {
        self.flags.set(fault::CAMERA);
        VisionFlags::count(&self.flags.0.camera_errors);
        self.consecutive_errors += 1;
        // Log the first of a streak, not every frame of it.
        if self.consecutive_errors == 1 {
            tracing::warn!("{e}");
        }
        if let Some(r) = &mut self.reopen
            && self.consecutive_errors >= r.cfg.after_errors.max(1)
        {
            r.next_attempt = r.cfg.clock.now() + r.wait;
            tracing::warn!(
                "camera closed after {} failed grabs; reopening in {:?}",
                self.consecutive_errors,
                r.wait
            );
            r.wait = (r.wait * 2).min(r.cfg.backoff_max);
            self.camera = None;
        }
    }

    /// Closed camera: wait for the back-off (real time: sleep a little;
    /// lockstep: only look at the stepped clock), then try to open it.
    fn try_reopen(&mut self) {
        self.flags.set(fault::CAMERA);
        let Some(r) = &mut self.reopen else {
            return;
        };
        let clock = r.cfg.clock.clone();
        let now = clock.now();
        if now < r.next_attempt {
            if !clock.is_stepped() {
                clock.sleep_until(r.next_attempt.min(now + REOPEN_POLL));
            }
            return;
        }
        let opened = (r.cfg.open)().and_then(|cam| {
            let [w, h] = cam.size();
            if [w, h] == self.expected_size {
                Ok(cam)
            } else {
                let [ew, eh] = self.expected_size;
                Err(CameraError::Open {
                    source_name: cam.name().to_owned(),
                    reason: format!("reopened camera delivers {w}x{h}, expected {ew}x{eh}"),
                })
            }
        });
        match opened {
            Ok(cam) => {
                tracing::info!("camera {} reopened", cam.name());
                VisionFlags::count(&self.flags.0.reopens);
                self.camera = Some(cam);
                // Still counts as failing until a good frame arrives, but
                // one more failure closes it again at once.
                self.consecutive_errors = r.cfg.after_errors.max(1) - 1;
            }
            Err(e) => {
                VisionFlags::count(&self.flags.0.reopen_failures);
                r.next_attempt = now + r.wait;
                tracing::warn!("{e}; next attempt in {:?}", r.wait);
                r.wait = (r.wait * 2).min(r.cfg.backoff_max);
            }
        }
    }
}

/// Mean absolute difference between horizontally neighbouring pixels
/// (green channel) above which a frame is taken for noise: independent
/// uniform bytes give 85, camera and rendered images of a table scene a
/// few units (their neighbours are strongly correlated), so a detector is
/// never asked to find corners in a corrupted frame — it might (a Canny
/// quadrilateral in noise is a consistent, plausible-looking quad).
pub const NOISE_MEAN_ABS_DIFF: f64 = 50.0;

/// Mean |g(x+1, y) − g(x, y)| over a sparse grid (every 4th row, every
/// 3rd column): about 5000 samples at 320×180. None for frames too small
/// to judge or whose buffer is short.
pub fn noise_level(frame: &Frame) -> Option<f64> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    if w < 8 || h < 8 || frame.rgb.len() < 3 * w * h {
        return None;
    }
    let (mut sum, mut n) = (0u64, 0u64);
    for y in (0..h).step_by(4) {
        let row = &frame.rgb[3 * w * y..3 * w * (y + 1)];
        for x in (0..w - 1).step_by(3) {
            let a = row[3 * x + 1];
            let b = row[3 * (x + 1) + 1];
            sum += u64::from(a.abs_diff(b));
            n += 1;
        }
    }
    Some(sum as f64 / n as f64)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_told_from_images() {
        let mut f = Frame::new(320, 180);
        // A smooth gradient with a sharp-edged bright rectangle.
        for y in 0..180usize {
            for x in 0..320usize {
                let v = if (100..200).contains(&x) && (50..120).contains(&y) {
                    230
                } else {
                    (x / 3 + y / 4) as u8
                };
                f.rgb[3 * (320 * y + x)..3 * (320 * y + x) + 3].fill(v);
            }
        }
        let smooth = noise_level(&f).unwrap();
        assert!(smooth < 10.0, "{smooth}");
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for b in &mut f.rgb {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            *b = (state >> 32) as u8;
        }
        let noisy = noise_level(&f).unwrap();
        assert!(noisy > NOISE_MEAN_ABS_DIFF, "{noisy}");
        assert!(noise_level(&Frame::new(0, 0)).is_none());
    }
}
