//! The supervisor: which [`Mode`] the loop is in, decided from the
//! operator's commands, the features' health and the error norm.
//!
//! ```text
//! idle ──start──▶ servoing ──‖e‖ < thr for dwell──▶ converged
//!                   │  ▲  ◀──‖e‖ > 2·thr────────────┘
//!     features lost │  │ fresh again
//!                   ▼  │
//!                 holding
//! any ──hardware error / bus down / NaN──▶ fault ──start──▶ servoing
//! ```
//! Only `servoing` moves the arm; every other mode commands zero velocity.
//! Fault is latched: only an operator `start` leaves it.
//!
//! With [`Supervisor::with_smoothing`] (the loop's setting) "‖e‖" in the
//! two convergence tests is the error low-pass filtered with a time
//! constant (first order, 0.1 s at the default 0.5 s dwell): a learned
//! detector's corners jitter by a few tenths of a pixel from frame to
//! frame, with single-frame excursions of over 1 px, and a raw test would
//! either need a threshold above every excursion or chatter.

use std::time::Duration;

use crate::telemetry::Mode;

/// Hysteresis: from converged back to servoing only when the error grows
/// past this multiple of the threshold (no chatter at the threshold).
pub const RESUME_FACTOR: f64 = 2.0;

/// Mode state machine.
#[derive(Debug, Clone)]
pub struct Supervisor {
    mode: Mode,
    threshold_px: f64,
    dwell: Duration,
    below_since: Option<Duration>,
    latched_faults: u32,
    /// Time constant of the error filter (zero: the raw error).
    tau: Duration,
    /// The filtered error and the time of its last update.
    smoothed: Option<(f64, Duration)>,
}

impl Supervisor {
    /// Start in idle. `threshold_px` in the controller's pixels.
    pub fn new(threshold_px: f64, dwell: Duration) -> Self {
        Self {
            mode: Mode::Idle,
            threshold_px,
            dwell,
            below_since: None,
            latched_faults: 0,
            tau: Duration::ZERO,
            smoothed: None,
        }
    }

    /// Test convergence on ‖e‖ low-pass filtered with time constant `tau`.
    pub fn with_smoothing(mut self, tau: Duration) -> Self {
        self.tau = tau;
        self
    }

    /// The error the convergence tests use: `error_px` through the
    /// first-order filter (the raw error without smoothing, on the first
    /// sample, or after the filter was reset).
    fn filtered(&mut self, now: Duration, error_px: f64) -> f64 {
        let e = match self.smoothed {
            Some((s, t)) if !self.tau.is_zero() && s.is_finite() && error_px.is_finite() => {
                let a = (now.saturating_sub(t).as_secs_f64() / self.tau.as_secs_f64()).min(1.0);
                s + a * (error_px - s)
            }
            _ => error_px,
        };
        self.smoothed = Some((e, now));
        e
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Fault flags latched when fault mode was entered.
    pub fn latched_faults(&self) -> u32 {
        self.latched_faults
    }

    /// Operator `start`: servo (from any mode, fault included).
    pub fn start(&mut self) {
        self.mode = Mode::Servoing;
        self.below_since = None;
        self.latched_faults = 0;
        self.smoothed = None;
    }

    /// Operator `stop`/`hold`: idle (a fault stays a fault).
    pub fn idle(&mut self) {
        if self.mode != Mode::Fault {
            self.mode = Mode::Idle;
        }
        self.below_since = None;
    }

    /// Enter (or stay in) fault mode with these flags.
    pub fn fault(&mut self, flags: u32) {
        self.mode = Mode::Fault;
        self.latched_faults |= flags;
        self.below_since = None;
    }

    /// One cycle's update from the features' health and the error norm.
    pub fn update(&mut self, now: Duration, features_valid: bool, error_px: f64) -> Mode {
        match self.mode {
            Mode::Idle | Mode::Fault => {}
            Mode::Servoing | Mode::Converged | Mode::Holding if !features_valid => {
                self.mode = Mode::Holding;
                self.below_since = None;
                self.smoothed = None;
            }
            Mode::Holding => self.mode = Mode::Servoing,
            Mode::Servoing => {
                let error_px = self.filtered(now, error_px);
                if error_px < self.threshold_px {
                    let since = *self.below_since.get_or_insert(now);
                    if now.saturating_sub(since) >= self.dwell {
                        self.mode = Mode::Converged;
                    }
                } else {
                    self.below_since = None;
                }
            }
            Mode::Converged => {
                let error_px = self.filtered(now, error_px);
                if error_px > RESUME_FACTOR * self.threshold_px {
                    self.mode = Mode::Servoing;
                    self.below_since = None;
                }
            }
        }
        self.mode
    }
}

/// The mode's name as `ctl status` reports it.
pub fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Idle => "idle",
        Mode::Servoing => "servoing",
        Mode::Converged => "converged",
        Mode::Holding => "holding",
        Mode::Fault => "fault",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(x: u64) -> Duration {
        Duration::from_millis(x)
    }

    #[test]
    fn full_cycle_of_modes() {
        let mut s = Supervisor::new(1.0, ms(100));
        assert_eq!(s.update(ms(0), true, 50.0), Mode::Idle);
        s.start();
        assert_eq!(s.update(ms(0), true, 50.0), Mode::Servoing);
        assert_eq!(s.update(ms(5), true, 0.5), Mode::Servoing);
        assert_eq!(s.update(ms(100), true, 0.5), Mode::Servoing);
        assert_eq!(s.update(ms(105), true, 0.5), Mode::Converged);
        assert_eq!(s.update(ms(110), true, 1.5), Mode::Converged, "hysteresis");
        assert_eq!(s.update(ms(115), true, 2.5), Mode::Servoing);
        assert_eq!(s.update(ms(120), false, 2.5), Mode::Holding);
        assert_eq!(s.update(ms(125), true, 2.5), Mode::Servoing);
        s.fault(4);
        assert_eq!(s.update(ms(130), true, 0.0), Mode::Fault);
        s.idle();
        assert_eq!(s.mode(), Mode::Fault, "stop does not clear a fault");
        assert_eq!(s.latched_faults(), 4);
        s.start();
        assert_eq!(s.mode(), Mode::Servoing);
        assert_eq!(s.latched_faults(), 0);
    }

    #[test]
    fn smoothing_rides_out_single_frame_excursions() {
        // 0.5 px with a 1.6 px frame every 10th cycle (5 ms cycles), a
        // 1 px threshold: raw, the dwell restarts at every excursion and
        // never completes; filtered (20 ms), it converges after the dwell
        // and stays converged.
        let e = |i: u64| if i % 10 == 9 { 1.6 } else { 0.5 };
        let mut raw = Supervisor::new(1.0, ms(100));
        let mut smooth = Supervisor::new(1.0, ms(100)).with_smoothing(ms(20));
        raw.start();
        smooth.start();
        let mut converged_at = None;
        for i in 0..200 {
            assert_eq!(
                raw.update(ms(5 * i), true, e(i)),
                Mode::Servoing,
                "raw, cycle {i}"
            );
            let m = smooth.update(ms(5 * i), true, e(i));
            if m == Mode::Converged && converged_at.is_none() {
                converged_at = Some(i);
            }
            if converged_at.is_some() {
                assert_eq!(m, Mode::Converged, "cycle {i}");
            }
        }
        let at = converged_at.expect("smoothed supervisor converged");
        assert!((20..=40).contains(&at), "converged at cycle {at}");
        // A real departure still resumes servoing.
        let mut m = Mode::Converged;
        for i in 200..230 {
            m = smooth.update(ms(5 * i), true, 5.0);
        }
        assert_eq!(m, Mode::Servoing);
    }

    #[test]
    fn dwell_restarts_when_error_rises() {
        let mut s = Supervisor::new(1.0, ms(100));
        s.start();
        s.update(ms(0), true, 0.5);
        s.update(ms(50), true, 1.2);
        assert_eq!(s.update(ms(120), true, 0.5), Mode::Servoing);
        assert_eq!(s.update(ms(220), true, 0.5), Mode::Converged);
    }
}
