//! A fault-injecting wrapper around any camera, for the fault campaign
//! (tests/it/fault/) and the soak run.
//!
//! The camera's fault *state* is the sim crate's
//! [`ibvs_sim::camera_fault::CameraFaultHandle`], the one
//! place camera faults are injected from; [`FaultyCamera`] is what makes a
//! real source (sim renderer, stamp camera, V4L2, replay) misbehave
//! accordingly.

use std::sync::Arc;
use std::time::Duration;

use ibvs_sim::camera_fault::{CameraFault, CameraFaultHandle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Camera, CameraError, CameraOpener, Frame};
use crate::clock::Clock;

/// A camera that misbehaves as its [`CameraFaultHandle`] says.
pub struct FaultyCamera {
    inner: Box<dyn Camera>,
    faults: CameraFaultHandle,
    clock: Arc<dyn Clock>,
    /// How long a stalled grab blocks before its timeout (real time only;
    /// in lockstep the loop owns time and the timeout is immediate).
    timeout: Duration,
    noise: ChaCha8Rng,
    name: String,
}

impl std::fmt::Debug for FaultyCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaultyCamera")
            .field("inner", &self.inner.name())
            .field("fault", &self.faults.get())
            .finish_non_exhaustive()
    }
}

impl FaultyCamera {
    /// Wrap `inner`; `timeout` is the camera's grab timeout.
    pub fn new(
        inner: Box<dyn Camera>,
        faults: CameraFaultHandle,
        clock: Arc<dyn Clock>,
        timeout: Duration,
        seed: u64,
    ) -> Self {
        let name = format!("{} (fault-injected)", inner.name());
        Self {
            inner,
            faults,
            clock,
            timeout,
            noise: ChaCha8Rng::seed_from_u64(seed),
            name,
        }
    }
}

impl Camera for FaultyCamera {
    fn grab(&mut self, frame: &mut Frame) -> Result<(), CameraError> {
        match self.faults.get() {
            CameraFault::None => self.inner.grab(frame),
            CameraFault::Stall => {
                self.faults.note_grab();
                if !self.clock.is_stepped() {
                    self.clock.sleep_until(self.clock.now() + self.timeout);
                }
                Err(CameraError::Timeout {
                    source_name: self.name.clone(),
                    timeout: self.timeout,
                })
            }
            CameraFault::Disconnect => {
                self.faults.note_grab();
                Err(CameraError::BadFrame {
                    source_name: self.name.clone(),
                    reason: "device disconnected (ENODEV)".into(),
                })
            }
            CameraFault::Garbage => {
                self.inner.grab(frame)?;
                self.faults.note_grab();
                if frame.width == 0 {
                    // A pixel-less source has nothing to spoil: make it a
                    // frame of noise at the advertised size.
                    let [w, h] = self.inner.size();
                    frame.reshape(w, h);
                }
                self.noise.fill(frame.rgb.as_mut_slice());
                Ok(())
            }
            CameraFault::WrongSize => {
                self.inner.grab(frame)?;
                self.faults.note_grab();
                let [w, h] = self.inner.size();
                frame.reshape((w / 2).max(1), (h / 2).max(1));
                Ok(())
            }
        }
    }

    fn size(&self) -> [u32; 2] {
        self.inner.size()
    }

    fn name(&self) -> &str {
        &self.name
    }
}

/// An opener for a [`FaultyCamera`] around what `open` opens: refused
/// while the handle says the device is disconnected.
pub fn faulty_opener(
    mut open: CameraOpener,
    faults: CameraFaultHandle,
    clock: Arc<dyn Clock>,
    timeout: Duration,
    seed: u64,
) -> CameraOpener {
    let mut opens = 0u64;
    Box::new(move || {
        if faults.get() == CameraFault::Disconnect {
            faults.note_refused_open();
            return Err(CameraError::Open {
                source_name: "sim camera".into(),
                reason: "no such device (disconnected)".into(),
            });
        }
        opens += 1;
        let inner = open()?;
        Ok(Box::new(FaultyCamera::new(
            inner,
            faults.clone(),
            clock.clone(),
            timeout,
            seed.wrapping_add(opens),
        )) as Box<dyn Camera>)
    })
}
