//! Time for the control loop: a real monotonic clock with absolute-deadline
//! sleeps, and a stepped clock for deterministic lockstep simulation.
//!
//! Both implement [`ibvs_sim::TimeSource`], so in a simulated run the mock
//! servo chain, its bus watchdog and the sim camera read the very clock the
//! control loop advances ("simulated time is one thing").

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// A monotonic clock the control loop can wait on.
///
/// `sleep_until` takes an *absolute* deadline so that a late wake-up does not
/// shift every later cycle (no drift), and so that a late cycle can skip to
/// the next deadline rather than burst to catch up.
pub trait Clock: ibvs_sim::TimeSource {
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

impl ibvs_sim::TimeSource for MonotonicClock {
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

impl ibvs_sim::TimeSource for StepClock {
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

#[cfg(test)]
mod tests {
    use super::*;
    use ibvs_sim::TimeSource;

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
}
