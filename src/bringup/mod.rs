//! Real-robot bring-up tools: slow position-mode moves to the configured
//! home and park poses ([`motion`]), the gripper ([`gripper`]), and the
//! pre-flight checks of `ibvsd doctor` ([`doctor`]).
//!
//! These talk to the servos with `dynamixel2`'s plain request/response
//! calls rather than through [`crate::servo::DynamixelBus`]: they run
//! before (or instead of) the control loop, are not time-critical, and
//! need registers the loop never touches (Operating Mode 3, Profile
//! Velocity/Acceleration, Goal Position).

pub mod doctor;
pub mod gripper;
pub mod motion;

/// Why a bring-up step failed. Every variant names the servo or key.
#[derive(Debug, thiserror::Error)]
pub enum BringupError {
    /// The serial port could not be opened.
    #[error("servo bus {port}: cannot open: {reason}")]
    Open {
        /// Port path.
        port: String,
        /// What went wrong.
        reason: String,
    },
    /// A servo transaction failed.
    #[error("servo {id}: {step}: {reason}")]
    Servo {
        /// Dynamixel id.
        id: u8,
        /// What was being done.
        step: &'static str,
        /// What went wrong.
        reason: String,
    },
    /// A target pose is not allowed.
    #[error("{key}: {reason}")]
    Target {
        /// The config key of the pose.
        key: String,
        /// Why it is refused.
        reason: String,
    },
    /// The move did not arrive in time.
    #[error(
        "move to {key} did not arrive within {timeout_s} s: joint errors {errors:?} rad \
         (blocked? raise robot.homing_timeout_s for slow profiles)"
    )]
    Timeout {
        /// The config key of the pose.
        key: String,
        /// The limit, s.
        timeout_s: f64,
        /// Target minus present, rad, per joint.
        errors: [f64; 4],
    },
    /// The config does not convert.
    #[error(transparent)]
    Convert(#[from] crate::config::ConvertError),
}
