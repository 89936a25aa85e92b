//! Time: the one notion of time every part reads, and the control loop's
//! clocks — a real monotonic clock with absolute-deadline sleeps, and a
//! stepped clock for deterministic lockstep simulation.
//!
//! In a simulated run the mock servo chain, its bus watchdog and the sim
//! camera read the very clock the control loop advances ("simulated time
//! is one thing", DESIGN.md).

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

/// A monotonic clock the control loop can wait on.
///
/// `sleep_until` takes an *absolute* deadline so that a late wake-up does not
/// shift every later cycle (no drift), and so that a late cycle can skip to
/// the next deadline rather than burst to catch up.
pub trait Clock: TimeSource {
    /// Block until `deadline` (time since the clock's epoch). Returns at once
    /// if the deadline has passed. A stepped clock jumps to the deadline.
    fn sleep_until(&self, deadline: Duration);

    /// True when time only moves when the loop advances it (lockstep).
    fn is_stepped(&self) -> bool {
        false
    }
}

/// `CLOCK_MONOTONIC`, with `clock_nanosleep(TIMER_ABSTIME)` sleeps.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl MonotonicClock {
    fn read() -> Duration {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
    }
}

impl TimeSource for MonotonicClock {
    fn now(&self) -> Duration {
        Self::read()
    }
}

impl Clock for MonotonicClock {
    fn sleep_until(&self, deadline: Duration) {
        let ts = libc::timespec {
            tv_sec: deadline.as_secs() as libc::time_t,
            tv_nsec: deadline.subsec_nanos() as libc::c_long,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            // EINTR: a signal arrived; the deadline is absolute, so just sleep again.
            if rc != libc::EINTR {
                break;
            }
        }
    }
}

/// Simulated time that moves only when advanced: one control period per
/// cycle in lockstep runs. Cheap to clone (shared).
#[derive(Debug, Clone, Default)]
pub struct StepClock {
    nanos: Arc<AtomicU64>,
}

impl StepClock {
    /// A clock at time zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Advance by `dt`.
    pub fn advance(&self, dt: Duration) {
        self.nanos.fetch_add(dt.as_nanos() as u64, Ordering::AcqRel);
    }

    /// Set the time, never backwards (monotonic by construction).
    pub fn advance_to(&self, t: Duration) {
        self.nanos.fetch_max(t.as_nanos() as u64, Ordering::AcqRel);
    }
}

impl TimeSource for StepClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.nanos.load(Ordering::Acquire))
    }
}

impl Clock for StepClock {
    fn sleep_until(&self, deadline: Duration) {
        self.advance_to(deadline);
    }

    fn is_stepped(&self) -> bool {
        true
    }
}

/// Real monotonic time since construction (epoch: when it was made), for
/// tools whose time starts at zero, such as the standalone simulator.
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
    fn monotonic_never_decreases() {
        let c = MonotonicClock;
        let mut last = c.now();
        for _ in 0..1000 {
            let t = c.now();
            assert!(t >= last);
            last = t;
        }
    }

    #[test]
    fn monotonic_sleep_reaches_deadline() {
        let c = MonotonicClock;
        let deadline = c.now() + Duration::from_millis(2);
        c.sleep_until(deadline);
        assert!(c.now() >= deadline);
    }

    #[test]
    fn step_clock_is_shared_and_monotonic() {
        let a = StepClock::new();
        let b = a.clone();
        a.advance(Duration::from_millis(5));
        assert_eq!(b.now(), Duration::from_millis(5));
        b.sleep_until(Duration::from_millis(3));
        assert_eq!(a.now(), Duration::from_millis(5), "never backwards");
        b.sleep_until(Duration::from_millis(10));
        assert_eq!(a.now(), Duration::from_millis(10));
        assert!(a.is_stepped());
    }

    #[test]
    fn system_monotonic_starts_near_zero() {
        let t = SystemMonotonic::new();
        assert!(t.now() < Duration::from_secs(1));
    }
}
