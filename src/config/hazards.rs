//! Configs that are well-formed key by key but unsafe together (issue 19):
//! each rule names the key to change and why. They run after every
//! section has validated on its own, so they may use the kinematics.
//!
//! - the Bus Watchdog is what stops the arm when the daemon is killed
//!   (kill -9, OOM, a crash): turning it off needs an explicit
//!   `servo.allow_no_watchdog = true`;
//! - one cycle's bus traffic must fit `servo.cycle_deadline_us` at
//!   `servo.baud`, or every cycle misses its replies;
//! - the camera at `robot.home` and at the goal (`ibvs.desired.joints`)
//!   must be inside `safety.workspace_box` and above
//!   `safety.min_camera_height_m`: the arm would otherwise be driven
//!   towards a pose the guards then refuse, or into the table;
//! - `safety.min_camera_height_m` itself at least [`MIN_CAMERA_HEIGHT_FLOOR`]:
//!   the camera body reaches below its optical centre, so a smaller floor
//!   lets the housing touch the table;
//! - `ibvs.feature_timeout_s` at most [`MAX_FEATURE_TIMEOUT_S`]: past it
//!   the loop would servo on corners that no frame has confirmed (held,
//!   or propagated open-loop) for longer than a person can react.

use super::check::{Check, ensure};
use super::{Config, DesiredFeatures};

/// Bytes on the wire in one control cycle: the goal velocity sync write
/// (34 B), the present velocity + position sync read (18 B) and four
/// status replies (4 × 19 B); benches/bus_cycle.rs measures the same.
pub const CYCLE_BYTES: u32 = 34 + 18 + 4 * 19;

/// The lowest `safety.min_camera_height_m` accepted, m.
pub const MIN_CAMERA_HEIGHT_FLOOR: f64 = 0.02;

/// The longest `ibvs.feature_timeout_s` accepted, s (14 frames of the
/// paper's ~7 Hz vision).
pub const MAX_FEATURE_TIMEOUT_S: f64 = 2.0;

/// Bits per byte on the bus: start, 8 data, stop.
const BITS_PER_BYTE: u32 = 10;

/// Time one cycle's traffic takes on the wire at `baud`, with each of
/// the four servos waiting `return_delay_us` before it answers, µs.
pub fn cycle_wire_time_us(baud: u32, return_delay_us: u16) -> f64 {
    f64::from(CYCLE_BYTES * BITS_PER_BYTE) / f64::from(baud) * 1e6
        + 4.0 * f64::from(return_delay_us)
}

pub(super) fn validate(cfg: &Config) -> Check {
    let s = &cfg.servo;
    ensure(
        s.bus_watchdog_ms != 0 || s.allow_no_watchdog,
        "servo.bus_watchdog_ms",
        || {
            "0 turns off the Bus Watchdog, which stops the arm when the daemon is killed; \
             set servo.allow_no_watchdog = true to accept that"
                .into()
        },
    )?;
    let wire = cycle_wire_time_us(s.baud, s.return_delay_us);
    ensure(wire < f64::from(s.cycle_deadline_us), "servo.baud", || {
        format!(
            "one cycle's {CYCLE_BYTES} bytes take {wire:.0} µs at {} baud (return delay \
                 {} µs included), more than servo.cycle_deadline_us = {}: use a faster baud",
            s.baud, s.return_delay_us, s.cycle_deadline_us
        )
    })?;
    let floor = cfg.safety.min_camera_height_m;
    ensure(
        floor >= MIN_CAMERA_HEIGHT_FLOOR,
        "safety.min_camera_height_m",
        || {
            format!(
                "{floor} m lets the camera's housing, which reaches below its optical centre, \
                 touch the table: use at least {MIN_CAMERA_HEIGHT_FLOOR} m"
            )
        },
    )?;
    let t = cfg.ibvs.feature_timeout_s;
    ensure(t <= MAX_FEATURE_TIMEOUT_S, "ibvs.feature_timeout_s", || {
        format!(
            "{t} s would servo on corners no frame has confirmed for that long; \
             use at most {MAX_FEATURE_TIMEOUT_S} s"
        )
    })?;
    camera_allowed(cfg, "robot.home", &cfg.robot.home)?;
    if let DesiredFeatures::Joints(q) = &cfg.ibvs.desired {
        camera_allowed(cfg, "ibvs.desired.joints", q)?;
    }
    Ok(())
}

/// The camera at joints `q` (config key `key`) is inside the workspace box
/// and above the minimum height over the table plane.
fn camera_allowed(cfg: &Config, key: &str, q: &[f64; 4]) -> Check {
    let Ok(arm) = cfg.arm() else {
        // The robot section already validated; a conversion error here is
        // reported where the arm is built.
        return Ok(());
    };
    let p = arm.camera_pose(q).translation.vector;
    let safety = &cfg.safety;
    let h = safety.height_above_table(&p.into());
    ensure(h >= safety.min_camera_height_m, key, || {
        format!(
            "puts the camera {h:.3} m above the table, below safety.min_camera_height_m = {}",
            safety.min_camera_height_m
        )
    })?;
    if let Some([lo, hi]) = safety.workspace_box {
        let inside = (0..3).all(|i| lo[i] <= p[i] && p[i] <= hi[i]);
        ensure(inside, key, || {
            format!(
                "puts the camera at [{:.3}, {:.3}, {:.3}] m, outside safety.workspace_box \
                 {lo:?} .. {hi:?}",
                p[0], p[1], p[2]
            )
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(cfg: &Config, key: &str, why: &str) {
        let e = validate(cfg).expect_err("an unsafe config must be refused");
        assert!(e.path == key && e.reason.contains(why), "{e:?}");
    }

    #[test]
    fn the_defaults_and_the_shipped_configs_are_safe() {
        validate(&Config::default()).unwrap();
        validate(&Config::embedded_sim().unwrap()).unwrap();
        let omx = Config::from_str(include_str!("../../config/omx.toml"), "omx.toml").unwrap();
        validate(&omx).unwrap();
    }

    #[test]
    fn no_watchdog_needs_an_explicit_yes() {
        let mut c = Config::default();
        c.servo.bus_watchdog_ms = 0;
        refused(&c, "servo.bus_watchdog_ms", "allow_no_watchdog");
        c.servo.allow_no_watchdog = true;
        validate(&c).unwrap();
    }

    #[test]
    fn the_bus_must_carry_a_cycle_within_its_deadline() {
        // 128 B at 1 Mbps: 1.28 ms, as benches/bus_cycle.rs states.
        assert!((cycle_wire_time_us(1_000_000, 0) - 1280.0).abs() < 1e-9);
        let mut c = Config::default();
        c.servo.baud = 57_600;
        refused(&c, "servo.baud", "57600 baud");
        c.servo.baud = 1_000_000;
        c.servo.return_delay_us = 500;
        refused(&c, "servo.baud", "return delay");
    }

    #[test]
    fn a_floor_at_the_table_and_long_blind_servoing_are_refused() {
        let mut c = Config::default();
        c.safety.min_camera_height_m = 0.0;
        refused(&c, "safety.min_camera_height_m", "touch the table");
        let mut c = Config::default();
        c.ibvs.feature_timeout_s = 5.0;
        refused(&c, "ibvs.feature_timeout_s", "at most 2 s");
        c.ibvs.feature_timeout_s = 2.0;
        validate(&c).unwrap();
    }

    #[test]
    fn home_and_goal_must_keep_the_camera_in_the_allowed_space() {
        let mut c = Config::default();
        c.safety.min_camera_height_m = 0.9;
        refused(&c, "robot.home", "below safety.min_camera_height_m");
        let mut c = Config::default();
        c.safety.workspace_box = Some([[-1.0, -1.0, 0.0], [1.0, 1.0, 0.05]]);
        refused(&c, "robot.home", "outside safety.workspace_box");
        // A goal pose the guards would refuse: the camera low over the
        // table. Make the minimum height lie between the camera heights at
        // home and at the goal, then swap the poses so the low one is the
        // goal.
        let mut c = Config::default();
        let DesiredFeatures::Joints(goal) = c.ibvs.desired else {
            unreachable!("the default goal is given as joints")
        };
        let height =
            |c: &Config, q: &[f64; 4]| c.arm().unwrap().camera_pose(q).translation.vector[2];
        let (hi_q, lo_q) = if height(&c, &goal) > height(&c, &c.robot.home) {
            (goal, c.robot.home)
        } else {
            (c.robot.home, goal)
        };
        c.safety.min_camera_height_m = 0.5 * (height(&c, &hi_q) + height(&c, &lo_q));
        c.robot.home = hi_q;
        c.ibvs.desired = DesiredFeatures::Joints(lo_q);
        refused(
            &c,
            "ibvs.desired.joints",
            "below safety.min_camera_height_m",
        );
        c.ibvs.desired = DesiredFeatures::Joints(hi_q);
        validate(&c).unwrap();
    }
}
