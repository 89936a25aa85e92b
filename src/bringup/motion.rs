//! `ibvsd home` / `ibvsd park`: move the arm to a configured pose in
//! position mode (Operating Mode 3) with a slow trapezoidal profile
//! (Profile Velocity / Profile Acceleration), wait until every joint has
//! arrived, then put the joints back in velocity mode (Operating Mode 1,
//! Goal Velocity 0, torque on: the arm holds where it arrived, ready for
//! the daemon).
//!
//! Before anything moves, the straight joint-space path is checked: the
//! target must lie inside the joint limits (less the safety margin), and
//! the camera must stay above `safety.min_camera_height_m` over the table
//! plane along the whole path; otherwise the move is refused.

use std::path::Path;
use std::time::{Duration, Instant};

use dynamixel2::Bus;

use super::BringupError;
use crate::config::Config;
use crate::servo::control_table as ct;
use crate::servo::units::{JointCalibration, VELOCITY_UNIT_RAD_S};
use crate::servo::{JointVec, N_JOINTS};

/// Operating Mode value: position control (one turn, 0–4095).
pub const MODE_POSITION: u8 = 3;
/// Profile Acceleration register (4 B, 214.577 rev/min² units).
pub const PROFILE_ACCELERATION: u16 = 108;
/// Profile Velocity register (4 B, 0.229 rev/min units).
pub const PROFILE_VELOCITY: u16 = 112;
/// Moving (1 B): 1 while the profile runs.
pub const MOVING: u16 = 122;
/// One Profile Acceleration unit, rad/s².
pub const ACCEL_UNIT_RAD_S2: f64 = 214.577 * std::f64::consts::TAU / 3600.0;

type RawBus = Bus<Vec<u8>, Vec<u8>>;

/// How a move is run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveSettings {
    /// Cruise speed, rad/s.
    pub speed: f64,
    /// Acceleration, rad/s².
    pub acceleration: f64,
    /// Arrived when every joint is this close, rad.
    pub tolerance: f64,
    /// Give up after this long.
    pub timeout: Duration,
    /// Poll period.
    pub poll: Duration,
}

impl MoveSettings {
    /// From `robot.homing_*`, speeds scaled by `safety.speed_scale`.
    pub fn from_config(cfg: &Config) -> Self {
        let r = &cfg.robot;
        let s = cfg.safety.speed_scale;
        Self {
            speed: r.homing_speed * s,
            acceleration: r.homing_acceleration * s,
            tolerance: r.homing_tolerance_rad,
            timeout: Duration::from_secs_f64(r.homing_timeout_s),
            poll: Duration::from_millis(20),
        }
    }
}

/// What a finished move measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveReport {
    /// Joint angles before, rad.
    pub start: JointVec,
    /// Joint angles at arrival, rad.
    pub end: JointVec,
    /// Target minus arrival, rad.
    pub errors: JointVec,
    /// Time taken.
    pub elapsed: Duration,
}

/// Check `target` (named `key` in errors) against the joint limits less
/// the margin, and the straight joint-space path from `start` against the
/// minimum camera height above the table plane.
pub fn check_path(
    cfg: &Config,
    key: &str,
    start: &JointVec,
    target: &JointVec,
) -> Result<(), BringupError> {
    let margin = cfg.safety.joint_limit_margin_rad;
    for (i, (&q, &[lo, hi])) in target.iter().zip(&cfg.robot.joint_limits).enumerate() {
        if !(q.is_finite() && q >= lo + margin && q <= hi - margin) {
            return Err(BringupError::Target {
                key: format!("{key}[{i}]"),
                reason: format!(
                    "{q} rad is outside joint {} limits [{lo}, {hi}] less the {margin} rad margin",
                    i + 1
                ),
            });
        }
    }
    let arm = cfg.arm()?;
    let min = cfg.safety.min_camera_height_m;
    for k in 0..=50 {
        let s = f64::from(k) / 50.0;
        let q: JointVec = std::array::from_fn(|i| start[i] + (target[i] - start[i]) * s);
        let p = arm.camera_pose(&q).translation.vector;
        let h = cfg.safety.height_above_table(&p.into());
        if h < min {
            return Err(BringupError::Target {
                key: key.to_string(),
                reason: format!(
                    "the straight joint path from {start:?} passes the camera {h:.3} m above the \
                     table at {q:?}, below safety.min_camera_height_m = {min}; move the arm by hand \
                     nearer the target first, or choose another pose"
                ),
            });
        }
    }
    Ok(())
}

/// Attempts per bus transfer. Every transfer here is idempotent (a read,
/// or a write of a register value), and a real bus (or a loaded host
/// serving the mock) loses the odd reply. dynamixel2 flushes the input
/// before each instruction, which catches a late reply that arrived in the
/// meantime, not one that arrives after the next request went out (the
/// daemon's start-up drains the line for that, `DynamixelBus::startup_transfer`;
/// these tools talk to the bare dynamixel2 bus, with no reader to drain it).
const ATTEMPTS: usize = 3;

/// Run `f` up to [`ATTEMPTS`] times; the last error if all fail.
pub(crate) fn retry<T>(
    mut f: impl FnMut() -> Result<T, dynamixel2::TransferError>,
) -> Result<T, dynamixel2::TransferError> {
    let mut last = None;
    for _ in 0..ATTEMPTS {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => last = Some(e),
        }
    }
    Err(last.expect("ATTEMPTS > 0"))
}

fn servo_err(id: u8, step: &'static str) -> impl Fn(dynamixel2::TransferError) -> BringupError {
    move |e| BringupError::Servo {
        id,
        step,
        reason: e.to_string(),
    }
}

/// The joints' calibration (sign +1, `robot.joint_offsets`), as the driver.
fn calibration(cfg: &Config) -> [JointCalibration; N_JOINTS] {
    std::array::from_fn(|i| JointCalibration {
        sign: 1.0,
        offset: cfg.robot.joint_offsets[i],
    })
}

/// Open the bus at `port` (the config's `servo.port`, or a mock's pty).
pub fn open_bus(port: &Path, baud: u32) -> Result<RawBus, BringupError> {
    Bus::open(port, baud).map_err(|e| BringupError::Open {
        port: port.display().to_string(),
        reason: e.to_string(),
    })
}

/// Present joint angles, rad.
pub fn read_joints(bus: &mut RawBus, cfg: &Config) -> Result<JointVec, BringupError> {
    let calib = calibration(cfg);
    let mut q = [0.0; N_JOINTS];
    for (i, &id) in cfg.servo.ids.iter().enumerate() {
        let t = retry(|| bus.read_u32(id, ct::PRESENT_POSITION))
            .map_err(servo_err(id, "read present position"))?
            .data as i32;
        q[i] = calib[i].joint_angle(t);
    }
    Ok(q)
}

/// Move to `target` (named `key`, e.g. `robot.home`) and restore velocity
/// mode. The bus must not be in use by a running daemon.
pub fn move_to(
    port: &Path,
    cfg: &Config,
    key: &str,
    target: &JointVec,
    settings: &MoveSettings,
) -> Result<MoveReport, BringupError> {
    let mut bus = open_bus(port, cfg.servo.baud)?;
    let ids = cfg.servo.ids;
    for &id in &ids {
        let p = retry(|| bus.ping(id)).map_err(servo_err(id, "ping"))?;
        if p.data.model != ct::MODEL_XM430_W350 {
            return Err(BringupError::Servo {
                id,
                step: "model check",
                reason: format!(
                    "model {} (expected {} = XM430-W350)",
                    p.data.model,
                    ct::MODEL_XM430_W350
                ),
            });
        }
        let hw = retry(|| bus.read_u8(id, ct::HARDWARE_ERROR_STATUS))
            .map_err(servo_err(id, "hardware error status"))?
            .data;
        if hw != 0 {
            return Err(BringupError::Servo {
                id,
                step: "hardware error status",
                reason: format!(
                    "{}; power-cycle or reboot the servo",
                    ct::describe_hardware_error(hw)
                ),
            });
        }
    }
    let start = read_joints(&mut bus, cfg)?;
    check_path(cfg, key, &start, target)?;
    let calib = calibration(cfg);
    let t0 = Instant::now();
    // Both profile registers are per joint; a common speed means the joint
    // with the longest way arrives last (no synchronisation needed for a
    // slow move through free space, which check_path has vetted).
    let pv = (settings.speed / VELOCITY_UNIT_RAD_S)
        .round()
        .clamp(1.0, 32767.0) as u32;
    let pa = (settings.acceleration / ACCEL_UNIT_RAD_S2)
        .round()
        .clamp(1.0, 32767.0) as u32;
    let result = (|| {
        for (i, &id) in ids.iter().enumerate() {
            retry(|| bus.write_u8(id, ct::TORQUE_ENABLE, 0))
                .map_err(servo_err(id, "torque off"))?;
            retry(|| bus.write_u8(id, ct::BUS_WATCHDOG, 0))
                .map_err(servo_err(id, "bus watchdog off"))?;
            retry(|| bus.write_u8(id, ct::OPERATING_MODE, MODE_POSITION))
                .map_err(servo_err(id, "operating mode 3 (position)"))?;
            retry(|| bus.write_u32(id, PROFILE_ACCELERATION, pa))
                .map_err(servo_err(id, "profile acceleration"))?;
            retry(|| bus.write_u32(id, PROFILE_VELOCITY, pv))
                .map_err(servo_err(id, "profile velocity"))?;
            // Torque on first: Goal Position then follows Present Position,
            // so nothing jumps before the goal is written.
            retry(|| bus.write_u8(id, ct::TORQUE_ENABLE, 1)).map_err(servo_err(id, "torque on"))?;
            let goal = calib[i].servo_ticks(target[i]);
            retry(|| bus.write_u32(id, ct::GOAL_POSITION, goal as u32))
                .map_err(servo_err(id, "goal position"))?;
        }
        // Arrived: within tolerance, the servos' Moving flag clear, and no
        // joint moved more than a tick since the last poll (Moving clears
        // below the Moving Threshold, ~0.24 rad/s, before the profile's
        // tail has settled).
        let tick = std::f64::consts::TAU / 4096.0;
        let mut last: Option<JointVec> = None;
        loop {
            std::thread::sleep(settings.poll);
            let q = read_joints(&mut bus, cfg)?;
            let settled = last.is_some_and(|l| (0..N_JOINTS).all(|i| (q[i] - l[i]).abs() <= tick));
            last = Some(q);
            let errors: JointVec = std::array::from_fn(|i| target[i] - q[i]);
            let mut moving = false;
            for &id in &ids {
                moving |= retry(|| bus.read_u8(id, MOVING))
                    .map_err(servo_err(id, "read moving"))?
                    .data
                    != 0;
            }
            if !moving && settled && errors.iter().all(|e| e.abs() <= settings.tolerance) {
                return Ok((q, errors));
            }
            if t0.elapsed() > settings.timeout {
                return Err(BringupError::Timeout {
                    key: key.to_string(),
                    timeout_s: settings.timeout.as_secs_f64(),
                    errors,
                });
            }
        }
    })();
    // Whatever happened: back to velocity mode with a zero goal and torque
    // on (the arm holds its pose; torque off would drop it).
    let restore = restore_velocity_mode(&mut bus, &ids);
    let (end, errors) = result?;
    restore?;
    Ok(MoveReport {
        start,
        end,
        errors,
        elapsed: t0.elapsed(),
    })
}

/// Operating Mode 1, Goal Velocity 0, torque on, for every joint.
pub fn restore_velocity_mode(bus: &mut RawBus, ids: &[u8]) -> Result<(), BringupError> {
    let mut first_err = None;
    for &id in ids {
        let r = (|| {
            retry(|| bus.write_u8(id, ct::TORQUE_ENABLE, 0))
                .map_err(servo_err(id, "torque off"))?;
            retry(|| bus.write_u8(id, ct::OPERATING_MODE, ct::MODE_VELOCITY))
                .map_err(servo_err(id, "operating mode 1 (velocity)"))?;
            retry(|| bus.write_u32(id, ct::GOAL_VELOCITY, 0))
                .map_err(servo_err(id, "zero goal velocity"))?;
            retry(|| bus.write_u8(id, ct::TORQUE_ENABLE, 1)).map_err(servo_err(id, "torque on"))?;
            Ok::<(), BringupError>(())
        })();
        if let (Err(e), None) = (r, &first_err) {
            first_err = Some(e);
        }
    }
    first_err.map_or(Ok(()), Err)
}
