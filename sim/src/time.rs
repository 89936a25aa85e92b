//! The one notion of time every simulated part reads.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// A monotonic time source. The daemon's clocks (real monotonic and stepped)
/// implement this, so the mock servo chain and the sim camera see exactly the
/// time the control loop sees.
pub trait TimeSource: Send + Sync {
    /// Time since the source's epoch. Never decreases.
    fn now(&self) -> Duration;
}

impl<T: TimeSource + ?Sized> TimeSource for Arc<T> {
    fn now(&self) -> Duration {
        (**self).now()
    }
}

/// A hand-advanced time source for the simulator's own tests (the daemon's
/// `StepClock` plays this role in lockstep runs).
#[derive(Debug, Default)]
pub struct ManualTime {
    nanos: AtomicU64,
}

impl ManualTime {
    /// A source starting at zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Advance by `dt`.
    pub fn advance(&self, dt: Duration) {
        self.nanos.fetch_add(dt.as_nanos() as u64, Ordering::AcqRel);
    }
}

impl TimeSource for ManualTime {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.nanos.load(Ordering::Acquire))
    }
}

/// Real monotonic time since construction, for the standalone simulator
/// binary (in the daemon, its own clocks play this role).
#[derive(Debug, Clone, Copy)]
pub struct SystemMonotonic {
    start: std::time::Instant,
}

impl SystemMonotonic {
    /// A source whose epoch is now.
    pub fn new() -> Self {
        Self {
            start: std::time::Instant::now(),
        }
    }
}

impl Default for SystemMonotonic {
    fn default() -> Self {
        Self::new()
    }
}

impl TimeSource for SystemMonotonic {
    fn now(&self) -> Duration {
        self.start.elapsed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_time_advances() {
        let t = ManualTime::new();
        assert_eq!(t.now(), Duration::ZERO);
        t.advance(Duration::from_millis(5));
        t.advance(Duration::from_millis(5));
        assert_eq!(t.now(), Duration::from_millis(10));
    }
}
