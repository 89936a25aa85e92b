//! The driver's configuration and its validation: independent of the
//! daemon's config file (which maps onto it), checked before any byte is
//! sent so a bad value never reaches a servo.

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::servo::control_table as ct;
use crate::servo::units::JointCalibration;
use crate::servo::{ConfigError, JointVec, N_JOINTS};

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
    /// from by then is reported as [`BusError::Timeout`](crate::servo::BusError::Timeout).
    pub cycle_deadline_us: u32,
    /// Drive Mode register value (0: normal direction, velocity-based
    /// profile). Direction is the sign's job, so 0 is right for the arm.
    pub drive_mode: u8,
    /// Torque off after zeroing velocity in [`JointBus::stop`](crate::servo::JointBus::stop). Default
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
    /// reported as [`BusError::FailureBudgetExhausted`](crate::servo::BusError::FailureBudgetExhausted) so the supervisor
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
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field: &'static str, reason: String| Err(ConfigError { field, reason });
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

#[cfg(test)]
mod tests {
    use super::*;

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
            Err(ConfigError { field, .. }) => field,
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
}
