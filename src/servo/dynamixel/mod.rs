//! The real servo bus: four XM430-W350-T joints (and an optional gripper) on
//! one Dynamixel Protocol 2.0 bus, through `dynamixel2` 0.9.1 / `serial2`.
//!
//! Why the per-cycle transactions are hand-rolled rather than
//! `Bus::sync_read_cb`: `dynamixel2` waits ~34 ms for *each* missing reply
//! (the official SDK's flat timeout), so one unplugged servo would stall the
//! 200 Hz control thread for 34 ms × N. Here every cycle writes the
//! instruction with [`dynamixel2::Bus::write_instruction`] and collects the
//! replies against one absolute deadline
//! ([`DynamixelConfig::cycle_deadline_us`]); a missing, corrupt or error
//! reply becomes a [`BusError`] naming the servo. The replies are parsed by
//! [`super::status::StatusReader`] rather than
//! `Bus::read_status_response_deadline`, whose 0.9.1 unstuffing mis-decodes
//! `FF FF FF FD` (see that module). Start-up, which is not time-critical and
//! moves only small values, uses `dynamixel2`'s ping/read/write as they are.
//!
//! Cycle shape the control loop should use: `read_state`, compute,
//! `write_velocities`, wait for the next period. After a failed transaction
//! the next one first waits for the line to go quiet (≥ 1 ms) so late
//! replies are not mistaken for fresh ones.
//!
//! Real hardware: a U2D2 (FTDI) adapter buffers bytes for 16 ms by default;
//! set its latency timer to 1 ms
//! (`echo 1 > /sys/bus/usb-serial/devices/ttyUSB0/latency_timer`, or a udev
//! rule) or every cycle misses its deadline.
//!
//! Files: `config` (the driver's settings and their validation),
//! `startup` (the start-up sequence, watchdog re-arm, gripper), `cycle`
//! (the per-cycle transactions, [`JointBus`](crate::servo::JointBus)), `errors` (`dynamixel2`'s
//! errors as [`BusError`]s).

mod config;
mod cycle;
mod errors;
mod startup;

use std::time::Duration;

use dynamixel2::instructions::SyncWriteData;

pub use config::DynamixelConfig;
pub use startup::step;

use super::control_table as ct;
use super::status::StatusReader;
use super::units::{self, JointCalibration};
use super::{BusError, JointVec, N_JOINTS, OpenError};

/// Counters for telemetry ("bus transaction time") and the supervisor.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BusStats {
    /// Wall time of the last `read_state` (instruction out to last reply in).
    pub last_read: Duration,
    /// Wall time of the last `write_velocities` (bytes handed to the port).
    pub last_write: Duration,
    /// Failed transactions in a row (0 after any success).
    pub consecutive_failures: u32,
    /// Failed transactions since open.
    pub total_failures: u64,
    /// Transactions since open.
    pub transactions: u64,
    /// Times the line was drained after a failure.
    pub resyncs: u64,
}

type RawBus = dynamixel2::Bus<Vec<u8>, Vec<u8>>;

/// Read/write buffer size: a whole health reply (94 B) with byte stuffing
/// to spare, and several queued replies.
const BUFFER_SIZE: usize = 1024;

/// The arm's Dynamixel chain. Implements [`JointBus`](crate::servo::JointBus).
///
/// Dropping it sends a best-effort zero velocity (an unwinding control
/// thread should not leave the arm moving); a killed process is covered by
/// the servos' Bus Watchdog instead.
pub struct DynamixelBus {
    bus: RawBus,
    reader: StatusReader,
    /// The last transaction failed: drain the line before the next one.
    resync: bool,
    cfg: DynamixelConfig,
    calib: [JointCalibration; N_JOINTS],
    velocity_limit: [u32; N_JOINTS],
    ceiling: [u32; N_JOINTS],
    stats: BusStats,
}

impl std::fmt::Debug for DynamixelBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DynamixelBus")
            .field("port", &self.cfg.port)
            .field("joint_ids", &self.cfg.joint_ids)
            .field("velocity_limit", &self.velocity_limit)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl DynamixelBus {
    /// Open the port and run the start-up sequence on every joint (then the
    /// gripper): ping, model check (1020), hardware error clear, torque off,
    /// Return Delay, Operating Mode 1, Drive Mode, read Velocity Limit, Bus
    /// Watchdog 0 then configured, Goal Velocity 0, torque on. The gripper
    /// gets Operating Mode 5 and no watchdog (it is not in the per-cycle
    /// traffic, so an armed watchdog would trip).
    pub fn open(cfg: DynamixelConfig) -> Result<Self, OpenError> {
        cfg.validate()?;
        let port_name = cfg.port.display().to_string();
        let open_err = |reason: String| OpenError::Port {
            port: port_name.clone(),
            reason,
        };
        let mut port = dynamixel2::serial2::SerialPort::open(&cfg.port, cfg.baud)
            .map_err(|e| open_err(e.to_string()))?;
        // A write that cannot complete within a cycle is a bus failure, not a wait.
        port.set_write_timeout(cfg.cycle_deadline().max(Duration::from_millis(10)))
            .map_err(|e| open_err(e.to_string()))?;
        let reader = StatusReader::new(
            port.try_clone().map_err(|e| open_err(e.to_string()))?,
            BUFFER_SIZE,
        );
        let bus = RawBus::with_buffers(port, vec![0; BUFFER_SIZE], vec![0; BUFFER_SIZE])
            .map_err(|e| open_err(format!("{e}")))?;
        let mut me = Self {
            bus,
            reader,
            resync: false,
            calib: cfg.calibration(),
            cfg,
            velocity_limit: [0; N_JOINTS],
            ceiling: [0; N_JOINTS],
            stats: BusStats::default(),
        };
        me.start_up()?;
        Ok(me)
    }

    /// The Velocity Limit (register units) each joint reported at start-up.
    pub fn velocity_limits(&self) -> [u32; N_JOINTS] {
        self.velocity_limit
    }

    /// Largest goal magnitude sent per joint, register units.
    pub fn goal_ceilings(&self) -> [u32; N_JOINTS] {
        self.ceiling
    }

    /// Largest joint speed the driver will command, rad/s per joint.
    pub fn max_joint_rates(&self) -> JointVec {
        self.ceiling
            .map(|c| f64::from(c) * units::VELOCITY_UNIT_RAD_S)
    }

    /// Transaction counters and timings.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// The configuration in use.
    pub fn config(&self) -> &DynamixelConfig {
        &self.cfg
    }

    /// Goal Velocity register values that `write_velocities(qdot)` would
    /// send (scaled to the ceilings, signs applied).
    pub fn goals_for(&self, qdot: &JointVec) -> Result<[i32; N_JOINTS], BusError> {
        units::goals_from_rates(qdot, &self.calib, &self.ceiling).map_err(|e| {
            BusError::InvalidGoal {
                id: self.cfg.joint_ids[e.joint],
                value: e.value,
            }
        })
    }
}

impl Drop for DynamixelBus {
    fn drop(&mut self) {
        // Best effort: an unwinding control thread must not leave the arm
        // moving. Errors are moot here (the watchdog is the backstop).
        let ids = self.cfg.joint_ids;
        let _ = self.bus.sync_write_u32(
            ct::GOAL_VELOCITY,
            ids.iter().map(|&motor_id| SyncWriteData {
                motor_id,
                data: 0u32,
            }),
        );
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;
    use crate::servo::JointBus;

    #[test]
    fn bus_is_a_sendable_joint_bus() {
        fn takes(_: Option<Box<dyn JointBus>>) {}
        fn send<T: Send>() {}
        send::<DynamixelBus>();
        takes(None::<Box<DynamixelBus>>.map(|b| b as Box<dyn JointBus>));
    }

    #[test]
    fn open_on_missing_port_is_an_open_error() {
        let cfg = DynamixelConfig {
            port: PathBuf::from("/nonexistent/ttyUSB9"),
            ..DynamixelConfig::default()
        };
        match DynamixelBus::open(cfg) {
            Err(OpenError::Port { port, .. }) => assert_eq!(port, "/nonexistent/ttyUSB9"),
            other => panic!("expected Open error, got {other:?}"),
        }
    }
}
