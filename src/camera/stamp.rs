//! A camera that delivers no pixels, only capture stamps: the frame source
//! for the `truth` detector, which reads the simulated world rather than an
//! image. Real time: paced at `camera.frame_rate` on absolute deadlines.
//! Lockstep: returns at once (the loop decides when vision runs).

use std::sync::Arc;
use std::time::Duration;

use crate::camera::{Camera, CameraError, Frame};
use crate::clock::Clock;

/// Empty frames stamped on the shared clock.
pub struct StampCamera {
    clock: Arc<dyn Clock>,
    /// Frame period in real time; None in lockstep.
    period: Option<Duration>,
    next: Option<Duration>,
    size: [u32; 2],
    seq: u64,
}

impl std::fmt::Debug for StampCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StampCamera")
            .field("period", &self.period)
            .field("seq", &self.seq)
            .finish_non_exhaustive()
    }
}

impl StampCamera {
    /// `size` is the resolution the truth corners are reported at (the
    /// frames themselves are 0×0); `period` None means lockstep.
    pub fn new(clock: Arc<dyn Clock>, size: [u32; 2], period: Option<Duration>) -> Self {
        Self {
            clock,
            period,
            next: None,
            size,
            seq: 0,
        }
    }
}

impl Camera for StampCamera {
    fn grab(&mut self, frame: &mut Frame) -> Result<(), CameraError> {
        if let Some(p) = self.period {
            let now = self.clock.now();
            let mut next = *self.next.get_or_insert(now);
            if next + p < now {
                next = now; // fell behind: no burst of frames
            }
            self.clock.sleep_until(next);
            self.next = Some(next + p);
        }
        frame.reshape(0, 0);
        frame.stamp = self.clock.now();
        frame.seq = self.seq;
        self.seq += 1;
        Ok(())
    }

    fn size(&self) -> [u32; 2] {
        self.size
    }

    fn name(&self) -> &str {
        "stamp (truth)"
    }
}
