//! Mock Dynamixel Protocol 2.0 servo chain (XM430-W350-T) on a pseudo-terminal.
//!
//! [`MockChain::spawn`] opens a pty pair, serves the OpenMANIPULATOR-X chain
//! (ids 11..=14 joints, 15 gripper by default) on the master side in a
//! thread, and hands out the slave path for the daemon's real Dynamixel
//! code (or ROBOTIS's SDK) to open. Everything timed — motion, Return Delay,
//! Bus Watchdog, overload — reads the shared [`TimeSource`](crate::TimeSource)
//! and is evaluated lazily at each packet or query, so a stepped clock makes
//! runs exact and deterministic.
//!
//! Modules: [`protocol`] (framing, CRC, stuffing, parser), [`table`] (control
//! table), `servo` (one servo's memory and motion model), `chain` (dispatch,
//! faults, pty serving). Fault injection is in [`crate::fault`].

mod chain;
pub mod protocol;
mod servo;
pub mod table;

pub use chain::{ChainArm, ChainConfig, MockChain, OMX_JOINT_LIMITS, baud_index};
pub use servo::{
    ACCEL_UNIT_RPM2, CENTER_TICKS, GoalItem, GoalRecord, GoalSource, OVERLOAD_AFTER, ServoSnapshot,
    TICKS_PER_RAD, VELOCITY_UNIT_RPM, WATCHDOG_UNIT, hw_error, rad_to_ticks, ticks_to_rad,
};

pub(crate) use chain::Shared;

/// True joint state of the mock arm, for the simulated camera.
pub trait ArmState: Send + Sync {
    /// ROBOTIS radians, joint ids in configured order, gripper excluded.
    fn joint_angles(&self) -> Vec<f64>;
}

/// Errors starting or running the mock chain.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("mock servo chain config: {0}")]
    Config(String),
    #[error("opening pseudo-terminal pair: {0}")]
    Pty(serialport::Error),
    #[error("creating tty link {path}: {source}")]
    Link {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("mock servo chain I/O: {0}")]
    Io(std::io::Error),
}
