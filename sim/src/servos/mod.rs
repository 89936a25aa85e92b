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
//! table), `servo` (one servo's memory; `servo/motion` its motion model),
//! `chain` (dispatch and faults), `transport` (pty serving). Fault injection
//! is in [`crate::fault`].
//!
//! The mock keeps its own control table and protocol codec on purpose, apart
//! from the daemon's driver (src/servo/dynamixel, dynamixel2): written from
//! the e-Manual a second time, they are an independent oracle of the driver's
//! bytes, and a mistake shared by both would have to be made twice.
//!
//! Deliberate simplifications (what the daemon's tests can rely on, and not):
//! - Sync/bulk read: each listed, plugged-in servo answers in list order even
//!   if an earlier one stays silent (dropped/unplugged), so a client sees
//!   exactly the missing id missing.
//! - Position modes (3, 4, 5) use a 1 ms-step trapezoid: good for homing,
//!   not exact like velocity mode. Current (0) and PWM (16) modes hold still.
//! - Not modelled: Homing Offset and Drive Mode (direction, time-based
//!   profile) in the present position, gravity/current, indirect addresses
//!   (read as 0), the Backup/Clear instructions (Instruction Error).
//! - An ID write or factory reset answers from the id the packet was sent to.
//! - The pty slave is held open by the mock so clients can come and go; a
//!   client that leaves unread replies behind leaves them for the next one
//!   (real clients flush input on open).

mod chain;
pub mod protocol;
mod servo;
pub mod table;
mod transport;

pub use chain::{ChainArm, ChainConfig, OMX_JOINT_LIMITS, baud_index};
pub use servo::{
    ACCEL_UNIT_RPM2, CENTER_TICKS, GoalItem, GoalRecord, GoalSource, OVERLOAD_AFTER, ServoSnapshot,
    TICKS_PER_RAD, VELOCITY_UNIT_RPM, WATCHDOG_UNIT, hw_error, rad_to_ticks, ticks_to_rad,
};
pub use transport::MockChain;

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
