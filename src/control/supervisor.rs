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
        }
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
            }
            Mode::Holding => self.mode = Mode::Servoing,
            Mode::Servoing => {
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
    fn dwell_restarts_when_error_rises() {
        let mut s = Supervisor::new(1.0, ms(100));
        s.start();
        s.update(ms(0), true, 0.5);
        s.update(ms(50), true, 1.2);
        assert_eq!(s.update(ms(120), true, 0.5), Mode::Servoing);
        assert_eq!(s.update(ms(220), true, 0.5), Mode::Converged);
    }
}
