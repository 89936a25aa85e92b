//! The loop's settings, converted once from the config into the
//! controller's units (detector pixels, seconds, cycles), and when a run
//! ends.

use std::time::Duration;

use super::safety;
use crate::config::Config;

/// Loop settings, in the controller's units (detector pixels, seconds).
#[derive(Debug, Clone, PartialEq)]
pub struct LoopSettings {
    /// Control period.
    pub period: Duration,
    /// Converged below this ‖e‖, px (detector resolution).
    pub convergence_px: f64,
    /// ... for this long.
    pub dwell: Duration,
    /// Features older than this are not used.
    pub feature_timeout: Duration,
    /// Propagate features over their age with ṡ = L·V.
    pub propagate: bool,
    /// Reject detections that move a corner more than this, px.
    pub max_jump_px: f64,
    /// Minimum camera height above the table, m.
    pub min_camera_height: f64,
    /// Joint limit margin, rad.
    pub limit_margin: f64,
    /// Consecutive failed bus cycles before fault mode.
    pub max_bus_errors: u32,
    /// Servo from the first cycle (sim) instead of waiting for `start`.
    pub autostart: bool,
    /// Lockstep: run vision every this many cycles.
    pub render_every: u32,
    /// Goal velocity register step, rad/s (error-diffusion dithering); None
    /// sends the rates as computed.
    pub velocity_quantum: Option<f64>,
    /// Scale from config pixels (intrinsics resolution) to detector pixels.
    pub pixel_scale: [f64; 2],
    /// First-run guards of `[safety]` (speed scale, table plane, box,
    /// camera twist and acceleration caps).
    pub guards: safety::Guards,
    /// Read the servos' health every this many cycles (0: never): the only
    /// way to see a servo that rebooted (torque off, watchdog disarmed)
    /// while it answers the per-cycle traffic normally.
    pub health_every: u32,
    /// The start-up sequence arms the bus watchdog: a servo found with it
    /// disarmed has lost its configuration.
    pub watchdog_armed: bool,
    /// `stop` switches torque off: torque off while idle is then expected,
    /// and the next `start` re-initialises the servos.
    pub torque_off_on_stop: bool,
    /// The start-up sequence configured the servos (torque on, watchdog
    /// armed). False in a dry run, which writes nothing: torque off and a
    /// disarmed watchdog are then the servos' own state, not a reboot.
    pub servos_configured: bool,
}

impl LoopSettings {
    /// From a validated config; pixel quantities scaled to detector pixels.
    pub fn from_config(cfg: &Config) -> Self {
        let [sx, sy] = cfg.pixel_scale();
        let scale = (sx * sy).sqrt();
        let i = &cfg.ibvs;
        Self {
            period: cfg.control_loop.period(),
            convergence_px: i.convergence_px * scale,
            dwell: Duration::from_secs_f64(i.convergence_dwell_s),
            feature_timeout: Duration::from_secs_f64(i.feature_timeout_s),
            propagate: i.propagate_features,
            max_jump_px: cfg.safety.max_corner_jump_px * scale,
            min_camera_height: cfg.safety.min_camera_height_m,
            limit_margin: cfg.safety.joint_limit_margin_rad,
            max_bus_errors: cfg.safety.max_bus_errors,
            autostart: false,
            render_every: cfg.sim.render_every.max(1),
            velocity_quantum: Some(crate::servo::units::VELOCITY_UNIT_RAD_S),
            pixel_scale: [sx, sy],
            guards: safety::Guards::from_config(&cfg.safety),
            health_every: health_every(cfg.servo.health_period_ms, cfg.control_loop.period()),
            watchdog_armed: cfg.servo.bus_watchdog_ms > 0,
            torque_off_on_stop: cfg.safety.torque_off_on_stop,
            servos_configured: true,
        }
    }
}

/// Cycles between health reads for a period in ms (0: off; at least 1).
fn health_every(period_ms: u32, cycle: Duration) -> u32 {
    if period_ms == 0 {
        return 0;
    }
    let n = (f64::from(period_ms) / 1e3 / cycle.as_secs_f64()).round();
    n.clamp(1.0, f64::from(u32::MAX)) as u32
}

/// When [`ControlLoop::run`](super::ControlLoop::run) ends (besides the stop flag).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopAfter {
    /// After this many cycles.
    Iterations(u64),
    /// After this much loop time (on the loop's clock).
    Duration(Duration),
    /// Only on the stop flag.
    Never,
}

impl StopAfter {
    /// Cycles to size the statistics buffers for (capped at ~87 min).
    pub(super) fn capacity(&self, period: Duration) -> usize {
        const MAX: usize = 1 << 20;
        match *self {
            StopAfter::Iterations(n) => (n as usize).min(MAX),
            StopAfter::Duration(d) => {
                ((d.as_secs_f64() / period.as_secs_f64()) as usize + 16).min(MAX)
            }
            StopAfter::Never => MAX,
        }
    }
}
