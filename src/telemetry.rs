//! The `State` message the control loop publishes once per cycle (iceoryx2
//! service `ibvsd/state`, see DESIGN.md).
//!
//! It is `#[repr(C)]`, `Copy`, fixed size and free of pointers so that it can
//! live in shared memory and be read by monitors built separately: a monitor
//! compiled from the same source sees the same layout, and `VERSION` changes
//! whenever the layout does. iceoryx2 matches publisher and subscriber by the
//! type name given to `ZeroCopySend` (and the size and alignment), so that
//! name is fixed here and carries the version: a monitor with another layout
//! cannot open the service at all instead of misreading it.
//!
//! - [`Publisher`] / [`Subscriber`] (module `ipc`): the iceoryx2 ports.
//! - [`BackgroundPublisher`]: the publisher behind a preallocated queue on
//!   its own thread, for callers that must not allocate (iceoryx2 0.10
//!   allocates one small handle per sample loan).
//! - [`StateSink`]: where the control loop puts each cycle's `State`
//!   (the publisher, a CSV file, a [`VecSink`] in tests); never fails.
//! - [`csv`]: the one CSV format for `ibvs-monitor record` and the daemon's
//!   `--record`.
//! - [`plot`]: the paper's Figs 3 and 4 and the twist, joint-velocity and
//!   mode plots of such a CSV (`ibvs-monitor plot`, `ibvsd run --plot`).

mod background;
pub mod csv;
mod ipc;
pub mod plot;
mod sink;

pub use background::BackgroundPublisher;
pub use ipc::{
    DEFAULT_MAX_SUBSCRIBERS, DEFAULT_SERVICE, DEFAULT_SUBSCRIBER_BUFFER, Publisher, Subscriber,
    TelemetryError,
};
pub use sink::{StateSink, VecSink};

use iceoryx2::prelude::ZeroCopySend;

/// Controller mode, as published.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Not servoing; waiting for `ctl start`.
    #[default]
    Idle = 0,
    /// Driving the feature error to zero.
    Servoing = 1,
    /// Error below threshold for the dwell time; velocity zero, watching.
    Converged = 2,
    /// Features lost or stale: velocity zero until they return.
    Holding = 3,
    /// A fault: velocity zero, operator action needed.
    Fault = 4,
}

impl Mode {
    /// Decode a published byte; unknown values read as `Fault`.
    pub fn from_u8(v: u8) -> Self {
        match v {
            0 => Self::Idle,
            1 => Self::Servoing,
            2 => Self::Converged,
            3 => Self::Holding,
            _ => Self::Fault,
        }
    }
}

/// Fault flags (bit set in [`State::faults`]).
pub mod fault {
    /// A servo reported a hardware error.
    pub const SERVO_HARDWARE: u32 = 1 << 0;
    /// Bus transactions failed beyond the budget.
    pub const BUS: u32 = 1 << 1;
    /// A NaN or infinity appeared in the control computation.
    pub const NUMERIC: u32 = 1 << 2;
    /// A joint is held at its limit.
    pub const JOINT_LIMIT: u32 = 1 << 3;
    /// The velocity command was saturated.
    pub const SATURATED: u32 = 1 << 4;
    /// The camera would go below the minimum height above the table.
    pub const MIN_HEIGHT: u32 = 1 << 5;
    /// A detection was rejected as an implausible jump.
    pub const CORNER_JUMP: u32 = 1 << 6;
    /// Features are stale (older than the timeout).
    pub const STALE_FEATURES: u32 = 1 << 7;
    /// The camera stalled or disappeared.
    pub const CAMERA: u32 = 1 << 8;
    /// The detector failed.
    pub const DETECTOR: u32 = 1 << 9;
    /// The servos' bus watchdog tripped.
    pub const WATCHDOG: u32 = 1 << 10;
    /// A servo lost its configuration (rebooted, power glitch): torque off
    /// or bus watchdog disarmed without the daemon asking. `ctl start`
    /// re-initialises it.
    pub const SERVO_RESET: u32 = 1 << 11;
}

/// One control cycle, as published to monitors.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("ibvsd::telemetry::State/v1")]
pub struct State {
    /// Layout version of this struct ([`State::VERSION`]).
    pub version: u32,
    /// [`Mode`] as a byte.
    pub mode: u8,
    /// 1 when the features used this cycle are valid.
    pub features_valid: u8,
    /// Explicit padding, always zero.
    pub _pad: [u8; 2],
    /// Cycle sequence number, +1 per cycle, no gaps.
    pub sequence: u64,
    /// Monotonic time of the cycle's start, ns.
    pub time_ns: u64,
    /// [`fault`] flags.
    pub faults: u32,
    /// Number of cycles that started late by more than one period.
    pub overruns: u32,
    /// Measured joint angles, rad (ROBOTIS convention).
    pub q: [f64; 4],
    /// Measured joint velocities, rad/s.
    pub qdot_measured: [f64; 4],
    /// Commanded joint velocities, rad/s.
    pub qdot_command: [f64; 4],
    /// Camera twist (vx, vy, vz, wx, wy, wz) in camera axes, m/s and rad/s.
    pub camera_twist: [f64; 6],
    /// Current corners (u1, v1, …, u4, v4), px.
    pub corners: [f64; 8],
    /// Desired corners, px.
    pub desired: [f64; 8],
    /// Age of the features used, s.
    pub feature_age: f64,
    /// ‖s* − s‖, px.
    pub error_norm: f64,
    /// Measured period of this cycle, s.
    pub period: f64,
    /// Lateness of this cycle's start against its deadline, s.
    pub jitter: f64,
    /// Duration of this cycle's bus transactions, s.
    pub bus_time: f64,
    /// Duration of the latest inference, s.
    pub inference_time: f64,
}

impl State {
    /// Bump whenever the layout changes.
    pub const VERSION: u32 = 1;

    /// The controller mode.
    pub fn mode(&self) -> Mode {
        Mode::from_u8(self.mode)
    }
}

const _: () = assert!(std::mem::size_of::<State>() == 352);
const _: () = assert!(std::mem::align_of::<State>() == 8);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_round_trips() {
        for m in [
            Mode::Idle,
            Mode::Servoing,
            Mode::Converged,
            Mode::Holding,
            Mode::Fault,
        ] {
            assert_eq!(Mode::from_u8(m as u8), m);
        }
        assert_eq!(Mode::from_u8(200), Mode::Fault);
    }

    #[test]
    fn shared_memory_type_name_carries_the_version() {
        // SAFETY: reading a constant name.
        let name = unsafe { <State as ZeroCopySend>::type_name() };
        assert_eq!(name, format!("ibvsd::telemetry::State/v{}", State::VERSION));
    }
}
