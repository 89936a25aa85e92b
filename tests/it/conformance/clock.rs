//! `Clock` conformance: time never goes back, a deadline in the past does
//! not wait, `sleep_until` returns at or after its deadline, and a stepped
//! clock lands exactly on it (the lockstep contract). Shared handles see one
//! time.

use std::sync::Arc;
use std::time::Duration;

use ibvsd::clock::{Clock, MonotonicClock, StepClock, TimeSource};

fn suite(clock: Arc<dyn Clock>) {
    let mut last = clock.now();
    for _ in 0..100 {
        let t = clock.now();
        assert!(t >= last, "time went back: {t:?} < {last:?}");
        last = t;
    }
    // A deadline already passed: no wait, no time travel.
    let before = clock.now();
    clock.sleep_until(before.saturating_sub(Duration::from_millis(50)));
    assert!(clock.now() >= before);
    // A deadline ahead: reached.
    let deadline = clock.now() + Duration::from_millis(3);
    clock.sleep_until(deadline);
    let after = clock.now();
    assert!(after >= deadline, "woke at {after:?} before {deadline:?}");
    if clock.is_stepped() {
        assert_eq!(after, deadline, "a stepped clock lands on the deadline");
    }
    // The same clock seen as the simulator's time source.
    let source: Arc<dyn TimeSource> = clock.clone();
    assert!(source.now() >= after);
}

#[test]
fn monotonic_clock_conforms() {
    suite(Arc::new(MonotonicClock));
}

#[test]
fn step_clock_conforms() {
    let c = StepClock::new();
    c.advance(Duration::from_secs(1));
    suite(Arc::new(c.clone()));
    assert!(c.is_stepped());
}
