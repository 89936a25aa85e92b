//! `ibvsd gripper open|close`: the gripper (id 15) stays in current-based
//! position mode (Operating Mode 5, whose Current Limit bounds the squeeze)
//! and only opens and closes.

use super::motion::retry;
use std::path::Path;
use std::time::{Duration, Instant};

use super::BringupError;
use super::motion::{MOVING, open_bus};
use crate::config::Config;
use crate::servo::control_table as ct;

/// Where the gripper ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GripperReport {
    /// Goal Position written, ticks.
    pub goal: i32,
    /// Present Position when it stopped moving (or at the timeout), ticks.
    pub present: i32,
}

/// Open (`true`) or close the gripper and wait up to `timeout` for it to
/// stop (a closed gripper holding an object stops short of its goal).
pub fn set(
    port: &Path,
    cfg: &Config,
    open: bool,
    timeout: Duration,
) -> Result<GripperReport, BringupError> {
    let id = cfg.servo.gripper_id;
    let err = |step: &'static str| {
        move |e: dynamixel2::TransferError| BringupError::Servo {
            id,
            step,
            reason: e.to_string(),
        }
    };
    let mut bus = open_bus(port, cfg.servo.baud)?;
    retry(|| bus.ping(id)).map_err(err("ping"))?;
    let mode = retry(|| bus.read_u8(id, ct::OPERATING_MODE))
        .map_err(err("read operating mode"))?
        .data;
    if mode != ct::MODE_CURRENT_BASED_POSITION {
        retry(|| bus.write_u8(id, ct::TORQUE_ENABLE, 0)).map_err(err("torque off"))?;
        retry(|| bus.write_u8(id, ct::OPERATING_MODE, ct::MODE_CURRENT_BASED_POSITION))
            .map_err(err("operating mode 5 (current-based position)"))?;
    }
    retry(|| bus.write_u8(id, ct::TORQUE_ENABLE, 1)).map_err(err("torque on"))?;
    let goal = if open {
        cfg.servo.gripper_open_ticks
    } else {
        cfg.servo.gripper_closed_ticks
    };
    retry(|| bus.write_u32(id, ct::GOAL_POSITION, goal as u32)).map_err(err("goal position"))?;
    let t0 = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(20));
        let moving = retry(|| bus.read_u8(id, MOVING))
            .map_err(err("read moving"))?
            .data
            != 0;
        if !moving || t0.elapsed() > timeout {
            let present = retry(|| bus.read_u32(id, ct::PRESENT_POSITION))
                .map_err(err("read present position"))?
                .data as i32;
            return Ok(GripperReport { goal, present });
        }
    }
}
