//! From the `[servo]`/`[safety]`/`[robot]` sections to the Dynamixel
//! driver's own configuration ([`DynamixelConfig`]).
//!
//! Kept apart from `convert.rs` (kinematics/IBVS glue) so the bus mapping is
//! decided in one small place: which config key feeds which driver field.

use super::Config;
use crate::servo::DynamixelConfig;

impl Config {
    /// The driver configuration for the joints of `[servo]`.
    ///
    /// `robot.joint_offsets` become the driver's joint offsets (q = servo
    /// angle + offset, sign +1: direction is the kinematics' business, via
    /// `robot.joint_signs`), `safety.max_bus_errors` becomes the driver's
    /// failure budget (so the driver itself reports a dead bus as
    /// `FailureBudgetExhausted`), `safety.torque_off_on_stop` its stop policy.
    /// `verify_goals` is on: a sync write gets no status, so reading the
    /// goals back is the only way to notice a servo that refuses them (a
    /// tripped bus watchdog after a stall, an out-of-range goal) instead of
    /// servoing on, believing the arm moves. It costs one more transaction
    /// per cycle (≈ 0.8 ms at 1 Mbps, inside a 5 ms period), and it is also
    /// the barrier lockstep simulation needs.
    pub fn dynamixel_config(&self) -> DynamixelConfig {
        let s = &self.servo;
        DynamixelConfig {
            port: s.port.clone(),
            baud: s.baud,
            joint_ids: s.ids,
            gripper_id: Some(s.gripper_id),
            return_delay_us: u32::from(s.return_delay_us),
            bus_watchdog_ms: u32::from(s.bus_watchdog_ms),
            joint_sign: [1.0; crate::servo::N_JOINTS],
            joint_offset: self.robot.joint_offsets,
            velocity_margin: 0.0,
            cycle_deadline_us: s.cycle_deadline_us,
            drive_mode: 0,
            torque_off_on_stop: self.safety.torque_off_on_stop,
            verify_goals: true,
            failure_budget: self.safety.max_bus_errors,
            gripper_open_ticks: s.gripper_open_ticks,
            gripper_closed_ticks: s.gripper_closed_ticks,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_sim_maps_onto_a_valid_driver_config() {
        let c = Config::embedded_sim().unwrap();
        let d = c.dynamixel_config();
        d.validate().unwrap();
        assert_eq!(d.joint_ids, [11, 12, 13, 14]);
        assert_eq!(d.gripper_id, Some(15));
        assert_eq!(d.bus_watchdog_ms, 100);
        assert_eq!(d.failure_budget, 5);
        assert!(!d.torque_off_on_stop);
        assert!(d.verify_goals);
    }
}
