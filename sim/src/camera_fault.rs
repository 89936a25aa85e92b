//! Camera fault injection: what the simulated camera does wrong, set from
//! any thread while the daemon runs. The daemon's wrapper around its camera
//! source (`ibvsd::camera::FaultyCamera`) reads it at every grab and every
//! reopen attempt, so camera faults, like servo faults ([`crate::fault`]),
//! are injected in one place.
//!
//! The modes are what a real UVC camera does on a bad day:
//! - [`CameraFault::Stall`]: no frame arrives (each grab ends in a timeout);
//! - [`CameraFault::Disconnect`]: the device is gone: grabs fail at once
//!   and so does every attempt to open it again, until it is cleared;
//! - [`CameraFault::Garbage`]: frames arrive, full of noise;
//! - [`CameraFault::WrongSize`]: frames arrive at half the width and height.

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

/// One camera fault mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraFault {
    /// Healthy.
    #[default]
    None,
    /// No frame arrives.
    Stall,
    /// The device disappeared (grab and open fail).
    Disconnect,
    /// Frames of random bytes.
    Garbage,
    /// Frames of half the configured width and height.
    WrongSize,
}

impl CameraFault {
    const ALL: [CameraFault; 5] = [
        CameraFault::None,
        CameraFault::Stall,
        CameraFault::Disconnect,
        CameraFault::Garbage,
        CameraFault::WrongSize,
    ];

    fn from_u8(v: u8) -> CameraFault {
        Self::ALL
            .get(usize::from(v))
            .copied()
            .unwrap_or(CameraFault::None)
    }
}

#[derive(Debug, Default)]
struct Shared {
    mode: AtomicU8,
    faulted_grabs: AtomicU64,
    refused_opens: AtomicU64,
}

/// Runtime control of a camera's faults. Clone + Send + Sync; clones share
/// the state.
#[derive(Debug, Clone, Default)]
pub struct CameraFaultHandle(Arc<Shared>);

impl CameraFaultHandle {
    /// A healthy camera.
    pub fn new() -> Self {
        Self::default()
    }

    /// Switch to `fault` (`CameraFault::None` clears).
    pub fn set(&self, fault: CameraFault) {
        self.0.mode.store(fault as u8, Ordering::Release);
    }

    /// Back to healthy.
    pub fn clear(&self) {
        self.set(CameraFault::None);
    }

    /// The current mode.
    pub fn get(&self) -> CameraFault {
        CameraFault::from_u8(self.0.mode.load(Ordering::Acquire))
    }

    /// Count a grab that the fault spoiled (for the wrapper).
    pub fn note_grab(&self) {
        self.0.faulted_grabs.fetch_add(1, Ordering::Relaxed);
    }

    /// Count an open refused while disconnected (for the wrapper).
    pub fn note_refused_open(&self) {
        self.0.refused_opens.fetch_add(1, Ordering::Relaxed);
    }

    /// Grabs spoiled so far.
    pub fn faulted_grabs(&self) -> u64 {
        self.0.faulted_grabs.load(Ordering::Relaxed)
    }

    /// Opens refused so far.
    pub fn refused_opens(&self) -> u64 {
        self.0.refused_opens.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_round_trip_and_clones_share() {
        let h = CameraFaultHandle::new();
        let c = h.clone();
        for f in CameraFault::ALL {
            h.set(f);
            assert_eq!(c.get(), f);
        }
        c.clear();
        assert_eq!(h.get(), CameraFault::None);
        h.note_grab();
        assert_eq!(c.faulted_grabs(), 1);
        let f: CameraFault = serde_json::from_str("\"wrong_size\"").unwrap();
        assert_eq!(f, CameraFault::WrongSize);
    }
}
