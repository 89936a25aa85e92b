//! Unit conversions between servo registers and joint quantities.
//!
//! Two frames: the *servo reading* (what the register says, turned into
//! radians with 2048 ticks = 0) and the *joint angle* in the ROBOTIS
//! convention the rest of the daemon uses. They differ by a per-joint sign
//! and offset from config ([`JointCalibration`]), so a servo mounted the
//! other way round or re-horned is a config change, not a code change.

use std::f64::consts::TAU;

/// Goal/Present Velocity unit: 0.229 rev/min, in rad/s.
///
/// DESIGN.md notes two candidates: the datasheet's 0.229 rev/min
/// (= 0.229·2π/60 = 0.0239808 rad/s) and ROBOTIS's model file's 0.0239691.
/// We take the datasheet value: it is what the firmware documents, the
/// mock chain models the same register, and the 0.05 % difference is far
/// below one unit of velocity resolution at the speeds IBVS commands.
pub const VELOCITY_UNIT_RAD_S: f64 = 0.229 * TAU / 60.0;

/// Encoder ticks per revolution.
pub const TICKS_PER_REV: f64 = 4096.0;

/// Tick value that reads as 0 rad.
pub const TICK_ZERO: i32 = 2048;

/// Radians per encoder tick.
pub const RAD_PER_TICK: f64 = TAU / TICKS_PER_REV;

/// Present Input Voltage unit, V.
pub const VOLTAGE_UNIT_V: f64 = 0.1;

/// Servo reading (Present Position, signed 32-bit, multi-turn) → rad.
pub fn ticks_to_rad(ticks: i32) -> f64 {
    (f64::from(ticks) - f64::from(TICK_ZERO)) * RAD_PER_TICK
}

/// Rad → nearest servo tick (for goal positions, e.g. the gripper).
/// Non-finite or out-of-range angles saturate at the i32 range.
pub fn rad_to_ticks(rad: f64) -> i32 {
    let t = (rad / RAD_PER_TICK).round() + f64::from(TICK_ZERO);
    if t.is_nan() {
        TICK_ZERO
    } else {
        t.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }
}

/// Velocity register value → rad/s.
pub fn units_to_rad_s(units: i32) -> f64 {
    f64::from(units) * VELOCITY_UNIT_RAD_S
}

/// Sign and offset between the servo reading and the ROBOTIS joint angle:
/// `joint = sign · servo + offset` (angles), `joint_rate = sign · servo_rate`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointCalibration {
    /// +1 or −1.
    pub sign: f64,
    /// rad.
    pub offset: f64,
}

impl Default for JointCalibration {
    fn default() -> Self {
        Self {
            sign: 1.0,
            offset: 0.0,
        }
    }
}

impl JointCalibration {
    /// Present Position ticks → joint angle, rad.
    pub fn joint_angle(&self, ticks: i32) -> f64 {
        self.sign * ticks_to_rad(ticks) + self.offset
    }

    /// Present Velocity units → joint rate, rad/s.
    pub fn joint_rate(&self, units: i32) -> f64 {
        self.sign * units_to_rad_s(units)
    }

    /// Joint angle → servo ticks (inverse of [`Self::joint_angle`]).
    pub fn servo_ticks(&self, joint_angle: f64) -> i32 {
        rad_to_ticks((joint_angle - self.offset) * self.sign)
    }

    /// Joint rate → servo rate in velocity units, unrounded.
    pub fn servo_rate_units(&self, joint_rate: f64) -> f64 {
        self.sign * joint_rate / VELOCITY_UNIT_RAD_S
    }
}

/// Largest goal-velocity magnitude the driver sends, in register units:
/// strictly below the Velocity Limit read back at start-up (a goal beyond
/// it is refused, and a sync write has no status to tell us), and below it
/// by the configured fractional `margin` as well.
///
/// `limit` must be ≥ 1 (a limit of 0 means the servo cannot move; start-up
/// refuses it).
pub fn goal_ceiling(limit: u32, margin: f64) -> u32 {
    let strict = limit.saturating_sub(1);
    let with_margin = (f64::from(limit) * (1.0 - margin)).floor();
    if with_margin.is_finite() && with_margin >= 0.0 {
        strict.min(with_margin as u32)
    } else {
        0
    }
}

/// A joint-velocity command with no finite value for one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonFiniteGoal {
    /// Index of the joint (0-based).
    pub joint: usize,
    /// The value given.
    pub value: f64,
}

/// Joint rates (rad/s) → Goal Velocity register values.
///
/// If any joint would exceed its ceiling, the whole vector is scaled down
/// by one factor, so the direction of motion in joint space is kept (the
/// same rule DESIGN.md's safety section uses for speed limits); clamping
/// each joint separately would bend the path. Every result satisfies
/// `|goal[i]| ≤ ceiling[i]`.
pub fn goals_from_rates<const N: usize>(
    rates: &[f64; N],
    calib: &[JointCalibration; N],
    ceiling: &[u32; N],
) -> Result<[i32; N], NonFiniteGoal> {
    let mut raw = [0.0f64; N];
    let mut scale = 1.0f64;
    for i in 0..N {
        if !rates[i].is_finite() {
            return Err(NonFiniteGoal {
                joint: i,
                value: rates[i],
            });
        }
        raw[i] = calib[i].servo_rate_units(rates[i]);
        let max = f64::from(ceiling[i]);
        if raw[i].abs() > max {
            scale = scale.min(max / raw[i].abs());
        }
    }
    let mut out = [0i32; N];
    for i in 0..N {
        let max = f64::from(ceiling[i]);
        // Rounding after scaling may step one unit over: clamp last.
        out[i] = (raw[i] * scale).round().clamp(-max, max) as i32;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn velocity_unit_is_datasheet_value() {
        assert!((VELOCITY_UNIT_RAD_S - 0.023_980_8).abs() < 1e-7);
        // 4.8 rad/s (joint speed limit) is ~200 units, the default Velocity Limit.
        assert!((4.8 / VELOCITY_UNIT_RAD_S - 200.16).abs() < 0.01);
    }

    #[test]
    fn ticks_centre_and_quarter_turn() {
        assert_eq!(ticks_to_rad(2048), 0.0);
        assert!((ticks_to_rad(3072) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((ticks_to_rad(0) + std::f64::consts::PI).abs() < 1e-12);
        // Multi-turn readings are signed 32-bit.
        assert!((ticks_to_rad(-2048) + TAU).abs() < 1e-12);
        assert_eq!(rad_to_ticks(0.0), 2048);
        assert_eq!(rad_to_ticks(f64::NAN), 2048);
        assert_eq!(rad_to_ticks(f64::INFINITY), i32::MAX);
    }

    #[test]
    fn calibration_sign_and_offset() {
        let c = JointCalibration {
            sign: -1.0,
            offset: 0.25,
        };
        // servo reads +π/2 → joint −π/2 + 0.25
        let q = c.joint_angle(3072);
        assert!((q - (0.25 - std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
        assert_eq!(c.servo_ticks(q), 3072);
        assert!((c.joint_rate(10) + 10.0 * VELOCITY_UNIT_RAD_S).abs() < 1e-12);
        assert!((c.servo_rate_units(-VELOCITY_UNIT_RAD_S) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn ceiling_is_strictly_below_limit() {
        assert_eq!(goal_ceiling(200, 0.0), 199);
        assert_eq!(goal_ceiling(200, 0.05), 190);
        assert_eq!(goal_ceiling(1, 0.0), 0);
        assert_eq!(goal_ceiling(0, 0.0), 0);
        assert_eq!(goal_ceiling(200, f64::NAN), 0);
    }

    #[test]
    fn goals_scale_whole_vector() {
        let calib = [JointCalibration::default(); 4];
        let ceiling = [100, 100, 100, 50];
        let u = VELOCITY_UNIT_RAD_S;
        // Joint 3 asks for 100 units (ceiling 50): everything halves.
        let g = goals_from_rates(&[10.0 * u, -40.0 * u, 0.0, 100.0 * u], &calib, &ceiling).unwrap();
        assert_eq!(g, [5, -20, 0, 50]);
        // Within the ceiling: rounded, untouched.
        let g = goals_from_rates(&[1.4 * u, -1.6 * u, 0.0, 0.0], &calib, &ceiling).unwrap();
        assert_eq!(g, [1, -2, 0, 0]);
        let e = goals_from_rates(&[0.0, f64::NAN, 0.0, 0.0], &calib, &ceiling).unwrap_err();
        assert_eq!(e.joint, 1);
    }

    proptest! {
        #[test]
        fn goals_never_exceed_ceiling(
            rates in proptest::array::uniform4(-1e6f64..1e6),
            ceil in proptest::array::uniform4(0u32..1024),
            signs in proptest::array::uniform4(proptest::bool::ANY),
        ) {
            let calib = signs.map(|s| JointCalibration { sign: if s { 1.0 } else { -1.0 }, offset: 0.0 });
            let g = goals_from_rates(&rates, &calib, &ceil).unwrap();
            for i in 0..4 {
                prop_assert!(g[i].unsigned_abs() <= ceil[i]);
                // Never reverses a joint's direction.
                let want = calib[i].servo_rate_units(rates[i]);
                prop_assert!(f64::from(g[i]) * want >= 0.0);
            }
        }

        #[test]
        fn ticks_round_trip(t in -1_000_000i32..1_000_000, sign in proptest::bool::ANY, off in -3.0f64..3.0) {
            let c = JointCalibration { sign: if sign { 1.0 } else { -1.0 }, offset: off };
            prop_assert_eq!(c.servo_ticks(c.joint_angle(t)), t);
        }
    }
}
