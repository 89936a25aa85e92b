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

use std::path::PathBuf;
use std::time::{Duration, Instant};

use dynamixel2::instructions::{SyncWriteData, instruction_id, packet_id};
use dynamixel2::{ReadError, TransferError, WriteError};
use serde::{Deserialize, Serialize};

use super::control_table as ct;
use super::status::{StatusError, StatusReader};
use super::units::{self, JointCalibration};
use super::{BusError, JointBus, JointState, JointVec, N_JOINTS, ServoHealth};

/// Attempts per start-up transfer; a servo that misses every ping is
/// declared missing.
const STARTUP_ATTEMPTS: u32 = 3;
/// Quiet time that proves no late reply is still coming during start-up
/// (not time-critical, so far longer than [`RESYNC_QUIET`]).
const STARTUP_QUIET: Duration = Duration::from_millis(20);

/// Start-up step names, as they appear in [`BusError::Startup`].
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

/// Driver configuration. Independent of the daemon's config file format;
/// the daemon's config maps onto it. Serde field names are the ones a TOML
/// `[servo]` table would use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DynamixelConfig {
    /// Serial device (U2D2: `/dev/ttyUSB0`; sim: the mock's pty).
    pub port: PathBuf,
    /// Baud rate, bit/s (the servos' Baud Rate register must match).
    pub baud: u32,
    /// Arm joint ids, in joint order (OpenMANIPULATOR-X: 11–14).
    pub joint_ids: [u8; N_JOINTS],
    /// Gripper id (15), or none. Never part of the joint vector.
    pub gripper_id: Option<u8>,
    /// Return Delay Time, µs (even, ≤ 508). 0: reply at once (the default
    /// 500 µs would add 2 ms to every 4-servo sync read).
    pub return_delay_us: u32,
    /// Bus Watchdog period, ms (multiple of 20, ≤ 2540); 0 disables it. With
    /// it armed, a servo whose bus goes quiet for this long stops itself, so
    /// a killed daemon stops the arm.
    pub bus_watchdog_ms: u32,
    /// Per-joint sign between servo reading and ROBOTIS joint angle (±1).
    pub joint_sign: JointVec,
    /// Per-joint offset, rad: `joint = sign · servo + offset`.
    pub joint_offset: JointVec,
    /// Fraction of the Velocity Limit kept in reserve (0 ≤ m < 1); goals
    /// are in any case strictly below the limit.
    pub velocity_margin: f64,
    /// Deadline for one bus transaction (sync read), µs. A servo not heard
    /// from by then is reported as [`BusError::Timeout`].
    pub cycle_deadline_us: u32,
    /// Drive Mode register value (0: normal direction, velocity-based
    /// profile). Direction is the sign's job, so 0 is right for the arm.
    pub drive_mode: u8,
    /// Torque off after zeroing velocity in [`JointBus::stop`]. Default
    /// false: the arm would fall with the camera.
    pub torque_off_on_stop: bool,
    /// After each Goal Velocity sync write, sync-read the goals back and
    /// compare. A sync write has no status, so this is the only way to see a
    /// goal the servo refused; it is also the barrier lockstep simulation
    /// needs (the mock applies a sync write whenever its thread gets to it,
    /// possibly after the stepped clock has moved on). Costs one more
    /// transaction per cycle (18 B + 4 × 15 B ≈ 0.8 ms at 1 Mbps).
    pub verify_goals: bool,
    /// Consecutive failed transactions tolerated; the next failure is
    /// reported as [`BusError::FailureBudgetExhausted`] so the supervisor
    /// can tell a glitch from a dead bus.
    pub failure_budget: u32,
    /// Gripper Goal Position when open, ticks.
    pub gripper_open_ticks: i32,
    /// Gripper Goal Position when closed, ticks.
    pub gripper_closed_ticks: i32,
}

impl Default for DynamixelConfig {
    fn default() -> Self {
        Self {
            port: PathBuf::from("/dev/ttyUSB0"),
            baud: 1_000_000,
            joint_ids: [11, 12, 13, 14],
            gripper_id: Some(15),
            return_delay_us: 0,
            bus_watchdog_ms: 100,
            joint_sign: [1.0; N_JOINTS],
            joint_offset: [0.0; N_JOINTS],
            velocity_margin: 0.0,
            cycle_deadline_us: 3_000,
            drive_mode: 0,
            torque_off_on_stop: false,
            verify_goals: false,
            failure_budget: 3,
            gripper_open_ticks: 2048 - 300,
            gripper_closed_ticks: 2048 + 300,
        }
    }
}

/// Highest id a servo may have (253 is reserved, 254 is broadcast).
const MAX_SERVO_ID: u8 = 252;

impl DynamixelConfig {
    /// Check every field; the error names the field and the bad value.
    pub fn validate(&self) -> Result<(), BusError> {
        let bad = |field: &'static str, reason: String| Err(BusError::Config { field, reason });
        if self.baud == 0 {
            return bad("baud", "must be > 0".into());
        }
        let mut all: Vec<u8> = self.joint_ids.to_vec();
        all.extend(self.gripper_id);
        for (i, id) in all.iter().enumerate() {
            if *id > MAX_SERVO_ID {
                return bad("joint_ids", format!("id {id} is not a servo id (0..=252)"));
            }
            if all[..i].contains(id) {
                return bad("joint_ids", format!("id {id} appears twice"));
            }
        }
        if !self
            .return_delay_us
            .is_multiple_of(ct::RETURN_DELAY_UNIT_US)
            || self.return_delay_us / ct::RETURN_DELAY_UNIT_US > ct::RETURN_DELAY_MAX
        {
            return bad(
                "return_delay_us",
                format!("{} is not an even number ≤ 508", self.return_delay_us),
            );
        }
        if !self
            .bus_watchdog_ms
            .is_multiple_of(ct::BUS_WATCHDOG_UNIT_MS)
            || self.bus_watchdog_ms / ct::BUS_WATCHDOG_UNIT_MS > ct::BUS_WATCHDOG_MAX
        {
            return bad(
                "bus_watchdog_ms",
                format!("{} is not a multiple of 20 ms ≤ 2540", self.bus_watchdog_ms),
            );
        }
        for (i, s) in self.joint_sign.iter().enumerate() {
            if *s != 1.0 && *s != -1.0 {
                return bad("joint_sign", format!("joint {}: {s} is not ±1", i + 1));
            }
        }
        for (i, o) in self.joint_offset.iter().enumerate() {
            if !o.is_finite() {
                return bad(
                    "joint_offset",
                    format!("joint {}: {o} is not finite", i + 1),
                );
            }
        }
        if !(0.0..1.0).contains(&self.velocity_margin) {
            return bad(
                "velocity_margin",
                format!("{} is not in [0, 1)", self.velocity_margin),
            );
        }
        if self.cycle_deadline_us == 0 {
            return bad("cycle_deadline_us", "must be > 0".into());
        }
        Ok(())
    }

    /// Per-joint calibration from `joint_sign` / `joint_offset`.
    pub fn calibration(&self) -> [JointCalibration; N_JOINTS] {
        std::array::from_fn(|i| JointCalibration {
            sign: self.joint_sign[i],
            offset: self.joint_offset[i],
        })
    }

    /// The transaction deadline as a duration.
    pub fn cycle_deadline(&self) -> Duration {
        Duration::from_micros(u64::from(self.cycle_deadline_us))
    }
}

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

/// Quiet time that proves no reply is still in flight (a 4-servo reply
/// train at 1 Mbps is < 0.1 ms per servo; the port's timer has 1 ms steps).
const RESYNC_QUIET: Duration = Duration::from_millis(1);
/// Bytes of a status packet around its parameters (header 9 + CRC 2).
const STATUS_OVERHEAD: u32 = 11;
/// Health block: Torque Enable (64) … Present Temperature (146).
const HEALTH_START: u16 = ct::TORQUE_ENABLE;
const HEALTH_LEN: u16 = ct::PRESENT_TEMPERATURE - ct::TORQUE_ENABLE + 1;
/// Read/write buffer size: a whole health reply (94 B) with byte stuffing
/// to spare, and several queued replies.
const BUFFER_SIZE: usize = 1024;

/// The arm's Dynamixel chain. Implements [`JointBus`].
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
    pub fn open(cfg: DynamixelConfig) -> Result<Self, BusError> {
        cfg.validate()?;
        let port_name = cfg.port.display().to_string();
        let open_err = |reason: String| BusError::Open {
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

    /// Re-run the start-up sequence (e.g. after a servo was rebooted to
    /// clear a hardware error, or a watchdog trip).
    pub fn start_up(&mut self) -> Result<(), BusError> {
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
    pub fn arm_watchdog(&mut self) -> Result<(), BusError> {
        for id in self.cfg.joint_ids {
            self.arm_watchdog_of(id)?;
        }
        Ok(())
    }

    /// Bus Watchdog of one joint: 0 first (it clears a tripped watchdog,
    /// −1, which refuses other values), then the configured period.
    fn arm_watchdog_of(&mut self, id: u8) -> Result<(), BusError> {
        self.write_u8(id, ct::BUS_WATCHDOG, 0, step::BUS_WATCHDOG)?;
        let wd = (self.cfg.bus_watchdog_ms / ct::BUS_WATCHDOG_UNIT_MS) as u8;
        if wd != 0 {
            self.write_u8(id, ct::BUS_WATCHDOG, wd, step::BUS_WATCHDOG)?;
        }
        Ok(())
    }

    /// Common part: ping, model, hardware error, torque off, return delay.
    fn start_common(&mut self, id: u8) -> Result<(), BusError> {
        let fail = |step: &'static str, reason: String| BusError::Startup { id, step, reason };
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

    fn start_joint(&mut self, id: u8) -> Result<u32, BusError> {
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
            return Err(BusError::Startup {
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

    fn start_gripper(&mut self, id: u8) -> Result<(), BusError> {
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
    ) -> Result<T, BusError> {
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
                    return Err(BusError::Startup {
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

    fn write_u8(&mut self, id: u8, addr: u16, v: u8, step: &'static str) -> Result<(), BusError> {
        self.startup_transfer(id, step, |bus| bus.write_u8(id, addr, v).map(drop))
    }

    fn write_u32(&mut self, id: u8, addr: u16, v: u32, step: &'static str) -> Result<(), BusError> {
        self.startup_transfer(id, step, |bus| bus.write_u32(id, addr, v).map(drop))
    }

    /// Open (`true`) or close the gripper: one Goal Position write to the
    /// gripper servo (current-based position mode limits the squeeze).
    pub fn gripper(&mut self, open: bool) -> Result<(), BusError> {
        let Some(id) = self.cfg.gripper_id else {
            return Err(BusError::Config {
                field: "gripper_id",
                reason: "no gripper configured".into(),
            });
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
        self.account(r)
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

    /// Before a transaction: after a failure, wait for the line to go quiet
    /// (bounded by the cycle deadline) so late replies are not mistaken for
    /// answers to this one.
    fn begin_transaction(&mut self) {
        if std::mem::take(&mut self.resync) {
            self.stats.resyncs += 1;
            self.reader
                .drain_until_quiet(RESYNC_QUIET, self.cfg.cycle_deadline());
        }
    }

    /// One sync write of Goal Velocity (raw register values) to all joints.
    fn sync_write_goals(&mut self, goals: &[i32; N_JOINTS]) -> Result<(), BusError> {
        self.begin_transaction();
        let t0 = Instant::now();
        let ids = self.cfg.joint_ids;
        let mut r = self
            .bus
            .sync_write_u32(
                ct::GOAL_VELOCITY,
                ids.iter()
                    .zip(goals.iter())
                    .map(|(&motor_id, &g)| SyncWriteData {
                        motor_id,
                        data: g as u32,
                    }),
            )
            .map_err(write_to_bus_error);
        if r.is_ok() && self.cfg.verify_goals {
            r = self.verify_goals(goals, t0 + self.cfg.cycle_deadline());
        }
        self.stats.last_write = t0.elapsed();
        self.account(r)
    }

    /// Read Goal Velocity back and compare with what was sent.
    fn verify_goals(&mut self, sent: &[i32; N_JOINTS], deadline: Instant) -> Result<(), BusError> {
        let ids = self.cfg.joint_ids;
        let mut back = [0i32; N_JOINTS];
        self.sync_read_deadline(&ids, ct::GOAL_VELOCITY, 4, deadline, false, |i, p| {
            back[i] = i32::from_le_bytes([p[0], p[1], p[2], p[3]]);
        })?;
        match (0..N_JOINTS).find(|&i| back[i] != sent[i]) {
            Some(i) => Err(BusError::GoalRefused {
                id: ids[i],
                sent: sent[i],
                read_back: back[i],
            }),
            None => Ok(()),
        }
    }

    /// Sync read `count` bytes at `address` from `ids` with one absolute
    /// deadline; `on_data(index, params)` per reply.
    fn sync_read_deadline(
        &mut self,
        ids: &[u8],
        address: u16,
        count: u16,
        deadline: Instant,
        accept_alert: bool,
        on_data: impl FnMut(usize, &[u8]),
    ) -> Result<(), BusError> {
        self.begin_transaction();
        self.reader.clear();
        self.bus
            .write_instruction(
                packet_id::BROADCAST,
                instruction_id::SYNC_READ,
                4 + ids.len(),
                |buf| {
                    buf[0..2].copy_from_slice(&address.to_le_bytes());
                    buf[2..4].copy_from_slice(&count.to_le_bytes());
                    buf[4..].copy_from_slice(ids);
                },
            )
            .map_err(write_to_bus_error)?;
        self.collect_replies(ids, count, deadline, accept_alert, on_data)
    }

    /// Collect one reply of `count` data bytes from each of `ids` before
    /// `deadline`. Replies come back in request order (each servo waits for
    /// the previous one on the wire), so a missing reply is blamed on the
    /// first servo not yet heard from; a corrupt frame on the id it claims
    /// (or, if that id is not one we asked, the first one not yet heard).
    /// With `accept_alert`, a status whose only error is the hardware alert
    /// bit is data (health reads report the alert themselves); otherwise it
    /// is a [`BusError::Status`].
    fn collect_replies(
        &mut self,
        ids: &[u8],
        count: u16,
        deadline: Instant,
        accept_alert: bool,
        mut on_data: impl FnMut(usize, &[u8]),
    ) -> Result<(), BusError> {
        let mut got = [false; 256];
        let mut received = 0;
        while received < ids.len() {
            let pending = ids
                .iter()
                .copied()
                .find(|id| !got[usize::from(*id)])
                .unwrap_or(ids[0]);
            let blame = |id: u8| if ids.contains(&id) { id } else { pending };
            let st = match self.reader.next(deadline) {
                Ok(st) => st,
                Err(StatusError::Timeout) => return Err(BusError::Timeout { id: pending }),
                Err(StatusError::Crc { id }) => {
                    return Err(BusError::Protocol {
                        id: blame(id),
                        reason: format!("CRC mismatch (frame claims id {id})"),
                    });
                }
                Err(StatusError::NotStatus { id, instruction }) => {
                    return Err(BusError::Protocol {
                        id: blame(id),
                        reason: format!("instruction {instruction:#04x} where a status was due"),
                    });
                }
                Err(StatusError::Io(e)) => return Err(BusError::Io(e)),
            };
            let id = st.id;
            let Some(idx) = ids.iter().position(|&x| x == id) else {
                return Err(BusError::Protocol {
                    id: pending,
                    reason: format!("reply from unexpected id {id}"),
                });
            };
            if got[usize::from(id)] {
                return Err(BusError::Protocol {
                    id,
                    reason: "duplicate reply".into(),
                });
            }
            let error = if accept_alert {
                st.error & 0x7f
            } else {
                st.error
            };
            if error != 0 {
                return Err(BusError::Status {
                    id,
                    code: st.error,
                    hardware_alert: st.error & 0x80 != 0,
                });
            }
            if st.params.len() != usize::from(count) {
                return Err(BusError::Protocol {
                    id,
                    reason: format!("{} data bytes, expected {count}", st.params.len()),
                });
            }
            on_data(idx, st.params);
            got[usize::from(id)] = true;
            received += 1;
        }
        Ok(())
    }

    /// Deadline for a sync read expecting `reply_bytes` data bytes from each
    /// of `n` servos: the configured cycle deadline, stretched by the wire
    /// time of the replies when they are long (health reads).
    fn deadline_for(&self, n: usize, reply_bytes: u16) -> Instant {
        let bits = u64::from(STATUS_OVERHEAD + u32::from(reply_bytes)) * 10 * n as u64;
        let wire = Duration::from_micros(bits * 1_000_000 / u64::from(self.cfg.baud));
        let base = self.cfg.cycle_deadline();
        Instant::now() + if wire * 2 > base { base + wire } else { base }
    }

    /// Book-keeping for the failure budget.
    fn account<T>(&mut self, r: Result<T, BusError>) -> Result<T, BusError> {
        self.stats.transactions += 1;
        match r {
            Ok(v) => {
                self.stats.consecutive_failures = 0;
                Ok(v)
            }
            Err(e) => {
                self.resync = true;
                self.stats.consecutive_failures += 1;
                self.stats.total_failures += 1;
                let n = self.stats.consecutive_failures;
                if n > self.cfg.failure_budget
                    && !matches!(e, BusError::FailureBudgetExhausted { .. })
                {
                    Err(BusError::FailureBudgetExhausted {
                        consecutive: n,
                        last: Box::new(e),
                    })
                } else {
                    Err(e)
                }
            }
        }
    }
}

impl JointBus for DynamixelBus {
    fn read_state(&mut self) -> Result<JointState, BusError> {
        let t0 = Instant::now();
        let deadline = t0 + self.cfg.cycle_deadline();
        let ids = self.cfg.joint_ids;
        let calib = self.calib;
        let mut st = JointState::default();
        let r = self.sync_read_deadline(&ids, ct::PRESENT_VELOCITY, 8, deadline, false, |i, p| {
            let vel = i32::from_le_bytes([p[0], p[1], p[2], p[3]]);
            let pos = i32::from_le_bytes([p[4], p[5], p[6], p[7]]);
            st.qdot[i] = calib[i].joint_rate(vel);
            st.q[i] = calib[i].joint_angle(pos);
        });
        self.stats.last_read = t0.elapsed();
        self.account(r).map(|()| st)
    }

    /// Non-finite input is refused: the joints are sent zero instead (the
    /// safe reading of a corrupt command) and [`BusError::InvalidGoal`]
    /// names the joint's servo.
    fn write_velocities(&mut self, qdot: &JointVec) -> Result<(), BusError> {
        match self.goals_for(qdot) {
            Ok(goals) => self.sync_write_goals(&goals),
            Err(e) => {
                self.sync_write_goals(&[0; N_JOINTS])?;
                Err(e)
            }
        }
    }

    /// The zero is always read back (whatever `verify_goals` says): a stop
    /// that did not land must be an error, not a belief.
    fn stop(&mut self) -> Result<(), BusError> {
        self.sync_write_goals(&[0; N_JOINTS])?;
        if !self.cfg.verify_goals {
            let deadline = Instant::now() + self.cfg.cycle_deadline();
            let r = self.verify_goals(&[0; N_JOINTS], deadline);
            self.account(r)?;
        }
        if self.cfg.torque_off_on_stop {
            for id in self.cfg.joint_ids {
                self.begin_transaction();
                let r = self
                    .bus
                    .write_u8(id, ct::TORQUE_ENABLE, 0)
                    .map(drop)
                    .map_err(|e| transfer_to_bus_error(id, e));
                self.account(r)?;
            }
        }
        Ok(())
    }

    fn health(&mut self) -> Result<[ServoHealth; N_JOINTS], BusError> {
        let ids = self.cfg.joint_ids;
        let deadline = self.deadline_for(ids.len(), HEALTH_LEN);
        let mut out = [ServoHealth::default(); N_JOINTS];
        let at = |p: &[u8], addr: u16| p[usize::from(addr - HEALTH_START)];
        let r = self.sync_read_deadline(&ids, HEALTH_START, HEALTH_LEN, deadline, true, |i, p| {
            let v = u16::from_le_bytes([
                at(p, ct::PRESENT_INPUT_VOLTAGE),
                at(p, ct::PRESENT_INPUT_VOLTAGE + 1),
            ]);
            out[i] = ServoHealth {
                id: ids[i],
                hardware_error: at(p, ct::HARDWARE_ERROR_STATUS),
                bus_watchdog: at(p, ct::BUS_WATCHDOG) as i8,
                torque_enabled: at(p, ct::TORQUE_ENABLE) != 0,
                voltage: f64::from(v) * units::VOLTAGE_UNIT_V,
                temperature: f64::from(at(p, ct::PRESENT_TEMPERATURE)),
            };
        });
        self.account(r.map(|()| out))
    }

    /// Part 0: Torque Enable (64) … Hardware Error Status (70), 7 bytes;
    /// part 1: Bus Watchdog (98), 1 byte. About 0.9 and 0.7 ms on the wire
    /// for four servos, against 4 ms for the whole block.
    fn health_part(
        &mut self,
        part: usize,
        out: &mut [ServoHealth; N_JOINTS],
    ) -> Result<(), BusError> {
        let ids = self.cfg.joint_ids;
        for (h, &id) in out.iter_mut().zip(ids.iter()) {
            h.id = id;
        }
        let r = match part {
            0 => {
                let len = ct::HARDWARE_ERROR_STATUS - ct::TORQUE_ENABLE + 1;
                let deadline = self.deadline_for(ids.len(), len);
                self.sync_read_deadline(&ids, ct::TORQUE_ENABLE, len, deadline, true, |i, p| {
                    out[i].torque_enabled = p[0] != 0;
                    out[i].hardware_error =
                        p[usize::from(ct::HARDWARE_ERROR_STATUS - ct::TORQUE_ENABLE)];
                })
            }
            1 => {
                let deadline = self.deadline_for(ids.len(), 1);
                self.sync_read_deadline(&ids, ct::BUS_WATCHDOG, 1, deadline, true, |i, p| {
                    out[i].bus_watchdog = p[0] as i8;
                })
            }
            _ => Ok(()),
        };
        self.account(r)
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

/// The alert bit in a status reply → [`BusError::Status`].
fn check_alert(id: u8, alert: bool) -> Result<(), BusError> {
    if alert {
        Err(BusError::Status {
            id,
            code: 0x80,
            hardware_alert: true,
        })
    } else {
        Ok(())
    }
}

fn write_to_bus_error(e: WriteError) -> BusError {
    match e {
        WriteError::Write(io) | WriteError::DiscardBuffer(io) => BusError::Io(io),
        WriteError::BufferTooSmall(b) => BusError::Io(std::io::Error::other(format!(
            "instruction of {} bytes does not fit the {}-byte write buffer",
            b.required_size, b.total_size
        ))),
    }
}

fn read_to_bus_error(id: u8, e: ReadError) -> BusError {
    match e {
        ReadError::Io(io) if io.kind() == std::io::ErrorKind::TimedOut => BusError::Timeout { id },
        ReadError::Io(io) => BusError::Io(io),
        ReadError::InvalidMessage(m) => BusError::Protocol {
            id,
            reason: m.to_string(),
        },
        ReadError::BufferFull(b) => BusError::Protocol {
            id,
            reason: format!("reply larger than the {}-byte read buffer", b.total_size),
        },
        ReadError::MotorError(m) => BusError::Status {
            id,
            code: m.raw,
            hardware_alert: m.alert(),
        },
    }
}

fn transfer_to_bus_error(id: u8, e: TransferError) -> BusError {
    match e {
        TransferError::WriteError(w) => write_to_bus_error(w),
        TransferError::ReadError(r) => read_to_bus_error(id, r),
    }
}

/// Human-readable start-up failure reason.
fn describe_transfer(e: &TransferError) -> String {
    match e {
        TransferError::ReadError(ReadError::Io(io))
            if io.kind() == std::io::ErrorKind::TimedOut =>
        {
            "no reply (timeout): servo missing, wrong id or baud rate".into()
        }
        TransferError::ReadError(ReadError::MotorError(m)) => format!(
            "status error {:#04x}: {}{}",
            m.raw,
            ct::describe_status_error(m.error_number()),
            if m.alert() { " (hardware alert)" } else { "" }
        ),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_is_a_sendable_joint_bus() {
        fn takes(_: Option<Box<dyn JointBus>>) {}
        fn send<T: Send>() {}
        send::<DynamixelBus>();
        takes(None::<Box<DynamixelBus>>.map(|b| b as Box<dyn JointBus>));
    }

    #[test]
    fn default_config_is_valid_and_matches_design() {
        let c = DynamixelConfig::default();
        c.validate().unwrap();
        assert_eq!(c.joint_ids, [11, 12, 13, 14]);
        assert_eq!(c.gripper_id, Some(15));
        assert_eq!(c.baud, 1_000_000);
        assert_eq!(c.return_delay_us, 0);
        assert!(!c.torque_off_on_stop);
        assert_eq!(c.bus_watchdog_ms % 20, 0);
    }

    fn field_of(c: DynamixelConfig) -> &'static str {
        match c.validate() {
            Err(BusError::Config { field, .. }) => field,
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn config_errors_name_the_field() {
        let d = DynamixelConfig::default;
        assert_eq!(
            field_of(DynamixelConfig {
                bus_watchdog_ms: 30,
                ..d()
            }),
            "bus_watchdog_ms"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                bus_watchdog_ms: 2560,
                ..d()
            }),
            "bus_watchdog_ms"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                return_delay_us: 3,
                ..d()
            }),
            "return_delay_us"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                return_delay_us: 510,
                ..d()
            }),
            "return_delay_us"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                joint_ids: [11, 12, 12, 14],
                ..d()
            }),
            "joint_ids"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                gripper_id: Some(14),
                ..d()
            }),
            "joint_ids"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                joint_ids: [11, 12, 13, 254],
                ..d()
            }),
            "joint_ids"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                joint_sign: [1.0, 0.5, 1.0, 1.0],
                ..d()
            }),
            "joint_sign"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                joint_offset: [0.0, f64::NAN, 0.0, 0.0],
                ..d()
            }),
            "joint_offset"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                velocity_margin: 1.0,
                ..d()
            }),
            "velocity_margin"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                velocity_margin: -0.1,
                ..d()
            }),
            "velocity_margin"
        );
        assert_eq!(
            field_of(DynamixelConfig {
                cycle_deadline_us: 0,
                ..d()
            }),
            "cycle_deadline_us"
        );
        assert_eq!(field_of(DynamixelConfig { baud: 0, ..d() }), "baud");
        DynamixelConfig {
            bus_watchdog_ms: 0,
            gripper_id: None,
            ..d()
        }
        .validate()
        .unwrap();
        DynamixelConfig {
            bus_watchdog_ms: 2540,
            return_delay_us: 508,
            ..d()
        }
        .validate()
        .unwrap();
    }

    #[test]
    fn config_from_toml_with_defaults() {
        let c: DynamixelConfig = toml::from_str(
            "port = \"/dev/ttyUSB1\"\nbus_watchdog_ms = 60\njoint_sign = [1.0, -1.0, -1.0, -1.0]\n",
        )
        .unwrap();
        assert_eq!(c.port, PathBuf::from("/dev/ttyUSB1"));
        assert_eq!(c.bus_watchdog_ms, 60);
        assert_eq!(c.joint_sign[1], -1.0);
        assert_eq!(c.joint_ids, [11, 12, 13, 14]);
        assert!(toml::from_str::<DynamixelConfig>("prot = \"x\"").is_err());
    }

    #[test]
    fn open_on_missing_port_is_an_open_error() {
        let cfg = DynamixelConfig {
            port: PathBuf::from("/nonexistent/ttyUSB9"),
            ..DynamixelConfig::default()
        };
        match DynamixelBus::open(cfg) {
            Err(BusError::Open { port, .. }) => assert_eq!(port, "/nonexistent/ttyUSB9"),
            other => panic!("expected Open error, got {other:?}"),
        }
    }

    #[test]
    fn read_errors_map_to_named_variants() {
        let timeout = ReadError::Io(std::io::ErrorKind::TimedOut.into());
        assert!(matches!(
            read_to_bus_error(12, timeout),
            BusError::Timeout { id: 12 }
        ));
        let motor = ReadError::MotorError(dynamixel2::MotorError { raw: 0x87 });
        assert!(matches!(
            read_to_bus_error(13, motor),
            BusError::Status {
                id: 13,
                code: 0x87,
                hardware_alert: true
            }
        ));
        let crc = ReadError::InvalidMessage(dynamixel2::InvalidMessage::InvalidChecksum(
            dynamixel2::InvalidChecksum {
                message: 1,
                computed: 2,
            },
        ));
        assert!(matches!(
            read_to_bus_error(14, crc),
            BusError::Protocol { id: 14, .. }
        ));
    }
}
