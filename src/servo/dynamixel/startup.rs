//! The start-up sequence (ping, model check, hardware error, EEPROM
//! settings, Velocity Limit, Bus Watchdog, zero goal, torque on), the
//! watchdog re-arm before the first cycle, and the gripper's one-off moves.
//! None of it is time-critical: every transfer is retried, and the line is
//! drained after a failure.

use std::time::Duration;

use super::errors::{check_alert, describe_transfer, transfer_to_bus_error};
use super::{DynamixelBus, RawBus};
use crate::servo::control_table as ct;
use crate::servo::units;
use crate::servo::{GripperError, N_JOINTS, StartupError};

/// Attempts per start-up transfer; a servo that misses every ping is
/// declared missing.
const STARTUP_ATTEMPTS: u32 = 3;
/// Quiet time that proves no late reply is still coming during start-up
/// (not time-critical, so far longer than [`RESYNC_QUIET`]).
const STARTUP_QUIET: Duration = Duration::from_millis(20);

/// Start-up step names, as they appear in [`StartupError::step`].
pub mod step {
    /// Ping the servo.
    pub const PING: &str = "ping";
    /// Model number from the ping reply.
    pub const MODEL: &str = "model check";
    /// Hardware Error Status must be clear.
    pub const HARDWARE_ERROR: &str = "hardware error status";
    /// Torque Enable ← 0 (EEPROM writes need torque off).
    pub const TORQUE_OFF: &str = "torque off";
    /// Return Delay Time (EEPROM).
    pub const RETURN_DELAY: &str = "return delay";
    /// Operating Mode (EEPROM).
    pub const OPERATING_MODE: &str = "operating mode";
    /// Drive Mode (EEPROM).
    pub const DRIVE_MODE: &str = "drive mode";
    /// Read back Velocity Limit.
    pub const VELOCITY_LIMIT: &str = "velocity limit";
    /// Bus Watchdog ← 0 (clears a trip), then the configured period.
    pub const BUS_WATCHDOG: &str = "bus watchdog";
    /// Goal Velocity ← 0 before torque comes on.
    pub const ZERO_GOAL: &str = "zero goal velocity";
    /// Torque Enable ← 1.
    pub const TORQUE_ON: &str = "torque on";
}

impl DynamixelBus {
    /// Re-run the start-up sequence (e.g. after a servo was rebooted to
    /// clear a hardware error, or a watchdog trip).
    pub fn start_up(&mut self) -> Result<(), StartupError> {
        // Replies still in flight from a failed cycle are not answers to us.
        if std::mem::take(&mut self.resync) {
            self.settle();
        }
        for i in 0..N_JOINTS {
            let id = self.cfg.joint_ids[i];
            let limit = self.start_joint(id)?;
            self.velocity_limit[i] = limit;
            self.ceiling[i] = units::goal_ceiling(limit, self.cfg.velocity_margin);
        }
        if let Some(id) = self.cfg.gripper_id {
            self.start_gripper(id)?;
        }
        self.stats.consecutive_failures = 0;
        Ok(())
    }

    /// Arm the joints' Bus Watchdog again (0 first, which also clears a
    /// trip, then the configured period). The control loop calls this right
    /// before its first cycle: start-up happens early in the daemon's
    /// build, and loading the model, opening the camera and rendering the
    /// first frame can take longer than the watchdog period, which would
    /// otherwise trip before the loop ever wrote a goal (nothing moves
    /// either way: start-up left every goal at 0).
    pub(super) fn arm_joint_watchdogs(&mut self) -> Result<(), StartupError> {
        for id in self.cfg.joint_ids {
            self.arm_watchdog_of(id)?;
        }
        Ok(())
    }

    /// Bus Watchdog of one joint: 0 first (it clears a tripped watchdog,
    /// −1, which refuses other values), then the configured period.
    fn arm_watchdog_of(&mut self, id: u8) -> Result<(), StartupError> {
        self.write_u8(id, ct::BUS_WATCHDOG, 0, step::BUS_WATCHDOG)?;
        let wd = (self.cfg.bus_watchdog_ms / ct::BUS_WATCHDOG_UNIT_MS) as u8;
        if wd != 0 {
            self.write_u8(id, ct::BUS_WATCHDOG, wd, step::BUS_WATCHDOG)?;
        }
        Ok(())
    }

    /// Common part: ping, model, hardware error, torque off, return delay.
    fn start_common(&mut self, id: u8) -> Result<(), StartupError> {
        let fail = |step: &'static str, reason: String| StartupError { id, step, reason };
        // A servo that was just powered (or a mock thread that was just
        // descheduled) can miss one ping; a missing servo misses them all.
        let ping = self.startup_transfer(id, step::PING, |bus| bus.ping(id))?;
        if ping.data.model != ct::MODEL_XM430_W350 {
            return Err(fail(
                step::MODEL,
                format!(
                    "model number {} (expected {} = XM430-W350)",
                    ping.data.model,
                    ct::MODEL_XM430_W350
                ),
            ));
        }
        let hw = self.startup_transfer(id, step::HARDWARE_ERROR, |bus| {
            bus.read_u8(id, ct::HARDWARE_ERROR_STATUS)
        })?;
        if hw.data != 0 {
            return Err(fail(
                step::HARDWARE_ERROR,
                format!(
                    "hardware error latched: {}; reboot the servo",
                    ct::describe_hardware_error(hw.data)
                ),
            ));
        }
        self.write_u8(id, ct::TORQUE_ENABLE, 0, step::TORQUE_OFF)?;
        let delay = (self.cfg.return_delay_us / ct::RETURN_DELAY_UNIT_US) as u8;
        self.write_u8(id, ct::RETURN_DELAY_TIME, delay, step::RETURN_DELAY)?;
        Ok(())
    }

    fn start_joint(&mut self, id: u8) -> Result<u32, StartupError> {
        self.start_common(id)?;
        self.write_u8(
            id,
            ct::OPERATING_MODE,
            ct::MODE_VELOCITY,
            step::OPERATING_MODE,
        )?;
        self.write_u8(id, ct::DRIVE_MODE, self.cfg.drive_mode, step::DRIVE_MODE)?;
        let limit = self
            .startup_transfer(id, step::VELOCITY_LIMIT, |bus| {
                bus.read_u32(id, ct::VELOCITY_LIMIT)
            })?
            .data;
        if limit == 0 || limit > i32::MAX as u32 {
            return Err(StartupError {
                id,
                step: step::VELOCITY_LIMIT,
                reason: format!("Velocity Limit {limit}: the joint could not move"),
            });
        }
        self.arm_watchdog_of(id)?;
        self.write_u32(id, ct::GOAL_VELOCITY, 0, step::ZERO_GOAL)?;
        self.write_u8(id, ct::TORQUE_ENABLE, 1, step::TORQUE_ON)?;
        Ok(limit)
    }

    fn start_gripper(&mut self, id: u8) -> Result<(), StartupError> {
        self.start_common(id)?;
        self.write_u8(
            id,
            ct::OPERATING_MODE,
            ct::MODE_CURRENT_BASED_POSITION,
            step::OPERATING_MODE,
        )?;
        self.write_u8(id, ct::BUS_WATCHDOG, 0, step::BUS_WATCHDOG)?;
        self.write_u8(id, ct::TORQUE_ENABLE, 1, step::TORQUE_ON)?;
        Ok(())
    }

    /// One start-up transfer, tried [`STARTUP_ATTEMPTS`] times. Every
    /// start-up transfer is idempotent (a ping, a read, a register write).
    /// After a failure the line is drained until it has been quiet for
    /// [`STARTUP_QUIET`]: a reply that missed its deadline (a loaded host,
    /// a servo just powered) would otherwise be taken as the answer to the
    /// next request — a ping's 3 bytes read as a 1-byte register, and every
    /// transfer after it one behind. A success after a failure drains too:
    /// it may have been the earlier attempt's late reply.
    fn startup_transfer<T>(
        &mut self,
        id: u8,
        step: &'static str,
        mut f: impl FnMut(&mut RawBus) -> Result<T, dynamixel2::TransferError>,
    ) -> Result<T, StartupError> {
        let mut attempt = 0;
        loop {
            attempt += 1;
            match f(&mut self.bus) {
                Ok(v) => {
                    if attempt > 1 {
                        self.settle();
                    }
                    return Ok(v);
                }
                Err(e) if attempt >= STARTUP_ATTEMPTS => {
                    self.settle();
                    return Err(StartupError {
                        id,
                        step,
                        reason: format!("{} ({attempt} attempts)", describe_transfer(&e)),
                    });
                }
                Err(_) => self.settle(),
            }
        }
    }

    /// Drain late replies (see [`DynamixelBus::startup_transfer`]).
    fn settle(&mut self) {
        self.reader
            .drain_until_quiet(STARTUP_QUIET, STARTUP_QUIET * STARTUP_ATTEMPTS * 4);
    }

    fn write_u8(
        &mut self,
        id: u8,
        addr: u16,
        v: u8,
        step: &'static str,
    ) -> Result<(), StartupError> {
        self.startup_transfer(id, step, |bus| bus.write_u8(id, addr, v).map(drop))
    }

    fn write_u32(
        &mut self,
        id: u8,
        addr: u16,
        v: u32,
        step: &'static str,
    ) -> Result<(), StartupError> {
        self.startup_transfer(id, step, |bus| bus.write_u32(id, addr, v).map(drop))
    }

    /// Open (`true`) or close the gripper: one Goal Position write to the
    /// gripper servo (current-based position mode limits the squeeze).
    pub fn gripper(&mut self, open: bool) -> Result<(), GripperError> {
        let Some(id) = self.cfg.gripper_id else {
            return Err(GripperError::NotConfigured);
        };
        let ticks = if open {
            self.cfg.gripper_open_ticks
        } else {
            self.cfg.gripper_closed_ticks
        };
        self.begin_transaction();
        let r = self.bus.write_u32(id, ct::GOAL_POSITION, ticks as u32);
        let r = r
            .map_err(|e| transfer_to_bus_error(id, e))
            .and_then(|resp| check_alert(id, resp.alert));
        Ok(self.account(r)?)
    }
}
