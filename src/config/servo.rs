//! `[servo]` (the Dynamixel bus) and `[safety]` (the supervisor's limits).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::check::{Check, ensure, in_range, non_negative, per_joint, positive};
use crate::servo::N_JOINTS;

/// Which bus the joints are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ServoBackend {
    /// A real serial port (U2D2) at `servo.port`.
    Serial,
    /// The mock servo chain of `ibvs-sim` on a pseudo-terminal; the daemon's
    /// real Dynamixel code talks to it byte for byte. `servo.port` is
    /// ignored (the pty is created at start).
    Sim,
}

/// Baud rates an XM430 supports (its Baud Rate register, values 0–7).
pub const DYNAMIXEL_BAUDS: [u32; 8] = [
    9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
];

/// Highest usable Dynamixel id (253 is reserved, 254 is broadcast).
pub const MAX_SERVO_ID: u8 = 252;

/// `[servo]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServoConfig {
    /// "sim" (default: a config that does not ask for hardware never opens
    /// a serial port) or "serial".
    pub backend: ServoBackend,
    /// Serial device. Default "/dev/ttyUSB0" (U2D2; set its latency_timer
    /// to 1).
    pub port: PathBuf,
    /// Bits per second, one of the XM430 rates. Default 1000000.
    pub baud: u32,
    /// Dynamixel ids of joints 1–4, in joint order. Default [11, 12, 13, 14].
    #[serde(deserialize_with = "per_joint")]
    pub ids: [u8; N_JOINTS],
    /// Gripper id (kept in current-based position mode, not a joint).
    /// Default 15.
    pub gripper_id: u8,
    /// Dynamixel protocol version; only 2 (default) is supported.
    pub protocol: u8,
    /// Return Delay Time written to the servos, µs (2 µs units, ≤ 508).
    /// Default 0: every µs of delay is bus time in each cycle.
    pub return_delay_us: u16,
    /// Bus Watchdog, ms: a servo that hears nothing for this long stops, so
    /// a killed daemon stops the arm. Multiple of 20, at most 2540 (127 ×
    /// 20 ms); 0 turns it off. Default 100.
    pub bus_watchdog_ms: u16,
    /// Accept `bus_watchdog_ms = 0`: without the watchdog a killed daemon
    /// leaves the servos at their last goal velocity. Default false (a
    /// config with the watchdog off is refused); when true, every start
    /// warns.
    pub allow_no_watchdog: bool,
    /// Time the bus transaction of one cycle may take, µs; a reply later
    /// than this counts as missing instead of stalling the loop. Must be
    /// below the control period. Default 3000.
    pub cycle_deadline_us: u32,
    /// Gripper Goal Position when open, ticks (current-based position
    /// mode). Default 1748 (2048 − 300).
    pub gripper_open_ticks: i32,
    /// Gripper Goal Position when closed, ticks. Default 2348.
    pub gripper_closed_ticks: i32,
    /// Read every joint servo's health (torque, hardware error, watchdog)
    /// every this many ms while the loop runs: a servo that rebooted or
    /// lost power answers the per-cycle traffic normally but has torque off
    /// and its watchdog disarmed, which only this read shows (fault mode;
    /// `ctl start` re-initialises). 0 turns it off. Default 200 (every 40th
    /// cycle at 200 Hz, read in two small pieces on consecutive cycles,
    /// each < 1 ms on the wire at 1 Mbps, so no cycle overruns for it).
    pub health_period_ms: u32,
}

impl Default for ServoConfig {
    fn default() -> Self {
        ServoConfig {
            backend: ServoBackend::Sim,
            port: PathBuf::from("/dev/ttyUSB0"),
            baud: 1_000_000,
            ids: [11, 12, 13, 14],
            gripper_id: 15,
            protocol: 2,
            return_delay_us: 0,
            bus_watchdog_ms: 100,
            allow_no_watchdog: false,
            cycle_deadline_us: 3000,
            gripper_open_ticks: 2048 - 300,
            gripper_closed_ticks: 2048 + 300,
            health_period_ms: 200,
        }
    }
}

impl ServoConfig {
    pub(crate) fn validate(&self, period_s: f64) -> Check {
        if self.backend == ServoBackend::Serial {
            ensure(!self.port.as_os_str().is_empty(), "servo.port", || {
                "backend = \"serial\" needs a serial device".into()
            })?;
        }
        ensure(DYNAMIXEL_BAUDS.contains(&self.baud), "servo.baud", || {
            format!(
                "{} is not a Dynamixel baud rate; use one of {DYNAMIXEL_BAUDS:?}",
                self.baud
            )
        })?;
        for (i, &id) in self.ids.iter().enumerate() {
            let path = format!("servo.ids[{i}]");
            in_range(&path, id, 0, MAX_SERVO_ID)?;
            if let Some(j) = self.ids[..i].iter().position(|&o| o == id) {
                return Err(super::Invalid::new(
                    path,
                    format!("id {id} is used twice (also servo.ids[{j}]); ids must be unique"),
                ));
            }
        }
        in_range("servo.gripper_id", self.gripper_id, 0, MAX_SERVO_ID)?;
        ensure(
            !self.ids.contains(&self.gripper_id),
            "servo.gripper_id",
            || format!("id {} is also a joint id in servo.ids", self.gripper_id),
        )?;
        ensure(self.protocol == 2, "servo.protocol", || {
            format!(
                "only Dynamixel Protocol 2.0 is supported, got {}",
                self.protocol
            )
        })?;
        ensure(
            self.return_delay_us.is_multiple_of(2) && self.return_delay_us <= 508,
            "servo.return_delay_us",
            || {
                format!(
                    "must be an even number of µs <= 508 (register in 2 µs units), got {}",
                    self.return_delay_us
                )
            },
        )?;
        for (path, t) in [
            ("servo.gripper_open_ticks", self.gripper_open_ticks),
            ("servo.gripper_closed_ticks", self.gripper_closed_ticks),
        ] {
            in_range(path, t, 0, 4095)?;
        }
        let w = self.bus_watchdog_ms;
        ensure(w.is_multiple_of(20), "servo.bus_watchdog_ms", || {
            format!("must be a multiple of 20 ms (the register's unit), got {w}")
        })?;
        ensure(w <= 127 * 20, "servo.bus_watchdog_ms", || {
            format!("must be <= 2540 ms (127 × 20 ms), got {w}")
        })?;
        let period_ms = period_s * 1e3;
        ensure(
            w == 0 || f64::from(w) > period_ms,
            "servo.bus_watchdog_ms",
            || {
                format!(
                    "{w} ms would trip between two cycles ({period_ms} ms apart); use more or 0 (off)"
                )
            },
        )?;
        in_range(
            "servo.health_period_ms",
            self.health_period_ms,
            0,
            3_600_000,
        )?;
        let deadline_s = f64::from(self.cycle_deadline_us) * 1e-6;
        ensure(
            self.cycle_deadline_us > 0 && deadline_s < period_s,
            "servo.cycle_deadline_us",
            || {
                format!(
                    "must be > 0 and below the control period ({} µs), got {}",
                    period_s * 1e6,
                    self.cycle_deadline_us
                )
            },
        )
    }
}

/// `[safety]`: limits the supervisor enforces on every command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// The camera origin must stay this many metres above the table plane
    /// (z = 0 in the base frame); motion that lowers it further is refused.
    /// Default 0.05.
    pub min_camera_height_m: f64,
    /// Corners that move more than this many pixels (intrinsics
    /// resolution) between two detections are rejected as implausible.
    /// Default 120.
    pub max_corner_jump_px: f64,
    /// Joint speed cap, rad/s: a command above it is scaled down as a whole
    /// (direction kept). ≤ robot.velocity_limit. Default 1.0.
    #[serde(deserialize_with = "per_joint")]
    pub max_joint_speed: [f64; N_JOINTS],
    /// A joint within this many rad of a limit and moving towards it is
    /// held and the law re-solved without it. Default 0.05.
    pub joint_limit_margin_rad: f64,
    /// Consecutive failed bus cycles before fault mode. Default 5.
    pub max_bus_errors: u32,
    /// On stop (SIGINT/SIGTERM, `ctl stop`) also switch torque off. Default
    /// false: the arm would drop with the camera.
    pub torque_off_on_stop: bool,
    /// Unit normal of the table plane in the base frame (n·p = offset);
    /// the minimum camera height is measured from it. Default [0, 0, 1]
    /// (`ibvsd calibrate table-plane` measures it).
    #[serde(deserialize_with = "super::check::arr")]
    pub table_normal: [f64; 3],
    /// Offset of the table plane along `table_normal`, m. Default 0 (the
    /// base stands on the table).
    pub table_offset_m: f64,
    /// First-run speed scale in (0, 1]: every joint speed cap and camera
    /// twist limit is multiplied by it. Default 1.
    pub speed_scale: f64,
    /// Cartesian box the camera origin must stay in (base frame, m): a
    /// command that would leave it is reduced to its component along the
    /// box face, never crossing it. `[[xmin, ymin, zmin], [xmax, ymax,
    /// zmax]]`. Default absent (no box).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workspace_box: Option<[[f64; 3]; 2]>,
    /// Most camera linear speed, m/s (command scaled as a whole). Default
    /// absent (no limit beyond the joint speeds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_camera_speed_m_s: Option<f64>,
    /// Most camera angular speed, rad/s. Default absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_camera_rate_rad_s: Option<f64>,
    /// Most change of camera linear velocity per second, m/s². Default
    /// absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_camera_accel_m_s2: Option<f64>,
    /// Most change of camera angular velocity per second, rad/s². Default
    /// absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_camera_angular_accel_rad_s2: Option<f64>,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            min_camera_height_m: 0.05,
            max_corner_jump_px: 120.0,
            max_joint_speed: [1.0; N_JOINTS],
            joint_limit_margin_rad: 0.05,
            max_bus_errors: 5,
            torque_off_on_stop: false,
            table_normal: [0.0, 0.0, 1.0],
            table_offset_m: 0.0,
            speed_scale: 1.0,
            workspace_box: None,
            max_camera_speed_m_s: None,
            max_camera_rate_rad_s: None,
            max_camera_accel_m_s2: None,
            max_camera_angular_accel_rad_s2: None,
        }
    }
}

impl SafetyConfig {
    /// Height of base-frame point `p` above the table plane
    /// (`table_normal` · p − `table_offset_m`), m: what
    /// `min_camera_height_m` is measured against.
    pub fn height_above_table(&self, p: &[f64; 3]) -> f64 {
        let n = self.table_normal;
        n[0] * p[0] + n[1] * p[1] + n[2] * p[2] - self.table_offset_m
    }

    pub(crate) fn validate(&self, velocity_limit: f64, limits: &[[f64; 2]; N_JOINTS]) -> Check {
        non_negative("safety.min_camera_height_m", self.min_camera_height_m, "m")?;
        positive("safety.max_corner_jump_px", self.max_corner_jump_px, "px")?;
        for (i, &s) in self.max_joint_speed.iter().enumerate() {
            let path = format!("safety.max_joint_speed[{i}]");
            positive(&path, s, "rad/s")?;
            ensure(s <= velocity_limit, &path, || {
                format!("{s} rad/s exceeds robot.velocity_limit ({velocity_limit} rad/s)")
            })?;
        }
        let m = self.joint_limit_margin_rad;
        non_negative("safety.joint_limit_margin_rad", m, "rad")?;
        for (i, &[lo, hi]) in limits.iter().enumerate() {
            ensure(2.0 * m < hi - lo, "safety.joint_limit_margin_rad", || {
                format!(
                    "{m} rad leaves no room in joint {} range [{lo}, {hi}]",
                    i + 1
                )
            })?;
        }
        in_range("safety.max_bus_errors", self.max_bus_errors, 1, 10_000)?;
        let n = self.table_normal;
        let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        ensure((norm - 1.0).abs() <= 1e-3, "safety.table_normal", || {
            format!("must be a unit vector, got {n:?} (norm {norm})")
        })?;
        ensure(n[2] > 0.5, "safety.table_normal", || {
            format!("must point up (z > 0.5): a table tilted more than 60° is a mistake, got {n:?}")
        })?;
        in_range("safety.table_offset_m", self.table_offset_m, -1.0, 1.0)?;
        ensure(
            self.speed_scale > 0.0 && self.speed_scale <= 1.0,
            "safety.speed_scale",
            || format!("must be in (0, 1], got {}", self.speed_scale),
        )?;
        if let Some([lo, hi]) = self.workspace_box {
            for i in 0..3 {
                ensure(lo[i] < hi[i], "safety.workspace_box", || {
                    format!("min must be < max on every axis, got {lo:?} .. {hi:?}")
                })?;
            }
        }
        for (path, v, unit) in [
            (
                "safety.max_camera_speed_m_s",
                self.max_camera_speed_m_s,
                "m/s",
            ),
            (
                "safety.max_camera_rate_rad_s",
                self.max_camera_rate_rad_s,
                "rad/s",
            ),
            (
                "safety.max_camera_accel_m_s2",
                self.max_camera_accel_m_s2,
                "m/s²",
            ),
            (
                "safety.max_camera_angular_accel_rad_s2",
                self.max_camera_angular_accel_rad_s2,
                "rad/s²",
            ),
        ] {
            if let Some(v) = v {
                positive(path, v, unit)?;
            }
        }
        Ok(())
    }
}
