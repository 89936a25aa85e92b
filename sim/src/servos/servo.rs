//! One simulated XM430-W350: control-table memory and write validation;
//! the motion model is servo/motion.rs.
//!
//! The model is evaluated lazily: nothing runs between packets. Every packet
//! or state query first calls [`Servo::advance`] with the time source's
//! `now()`, which integrates the motion exactly (piecewise: acceleration ramp,
//! then constant velocity) and fires time-based events — a Bus Watchdog trip,
//! hitting a mechanical stop, the overload after pushing into a stop for 1 s —
//! at their exact instants. In lockstep with a stepped clock this is fully
//! deterministic.

use std::f64::consts::TAU;
use std::time::Duration;

use super::protocol::status_error as se;
use super::table::{self, Access, EEPROM_END, ITEMS, MEMORY_SIZE, Range, addr};

mod motion;

/// Ticks per radian (4096 ticks per revolution).
pub const TICKS_PER_RAD: f64 = 4096.0 / TAU;
/// Present Position of 0 rad.
pub const CENTER_TICKS: f64 = 2048.0;
/// Goal/Present Velocity unit in rev/min.
pub const VELOCITY_UNIT_RPM: f64 = 0.229;
/// Profile Acceleration unit in rev/min².
pub const ACCEL_UNIT_RPM2: f64 = 214.577;
/// How long a joint may push into a mechanical stop before Overload trips.
pub const OVERLOAD_AFTER: Duration = Duration::from_secs(1);
/// Bus Watchdog unit.
pub const WATCHDOG_UNIT: Duration = Duration::from_millis(20);

/// Hardware Error Status bits (address 70).
pub mod hw_error {
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    pub const OVERHEATING: u8 = 1 << 2;
    pub const MOTOR_ENCODER: u8 = 1 << 3;
    pub const ELECTRICAL_SHOCK: u8 = 1 << 4;
    pub const OVERLOAD: u8 = 1 << 5;
}

/// Position (ticks) per second for one velocity unit.
const TICKS_PER_S_PER_VEL_UNIT: f64 = VELOCITY_UNIT_RPM / 60.0 * 4096.0;
/// Velocity units per second for one Profile Acceleration unit.
const VEL_UNITS_PER_S_PER_ACCEL_UNIT: f64 = ACCEL_UNIT_RPM2 / 60.0 / VELOCITY_UNIT_RPM;

/// Convert ROBOTIS radians to ticks.
pub fn rad_to_ticks(rad: f64) -> f64 {
    CENTER_TICKS + rad * TICKS_PER_RAD
}

/// Convert ticks to ROBOTIS radians.
pub fn ticks_to_rad(ticks: f64) -> f64 {
    (ticks - CENTER_TICKS) / TICKS_PER_RAD
}

/// Which goal item a [`GoalRecord`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GoalItem {
    Velocity,
    Position,
    Pwm,
    Current,
}

impl GoalItem {
    fn from_addr(a: u16) -> Option<Self> {
        match a {
            addr::GOAL_VELOCITY => Some(Self::Velocity),
            addr::GOAL_POSITION => Some(Self::Position),
            addr::GOAL_PWM => Some(Self::Pwm),
            addr::GOAL_CURRENT => Some(Self::Current),
            _ => None,
        }
    }
}

/// Who set a goal: a packet on the wire, or the servo itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GoalSource {
    /// A write / reg write + action / sync write / bulk write.
    Wire,
    /// The Bus Watchdog stopped the motor.
    Watchdog,
    /// A reboot or factory reset restored RAM defaults.
    Reset,
}

/// One goal the mock applied or refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GoalRecord {
    /// Time-source time of the packet (or of the internal event).
    pub time: Duration,
    pub id: u8,
    pub item: GoalItem,
    pub value: i32,
    pub applied: bool,
    pub source: GoalSource,
}

/// A servo's state as tests want to see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSnapshot {
    pub id: u8,
    pub torque_enabled: bool,
    pub operating_mode: u8,
    pub goal_velocity: i32,
    pub goal_position: i32,
    pub profile_acceleration: u32,
    pub velocity_limit: u32,
    pub present_position: i32,
    pub present_velocity: i32,
    /// Exact model position in ticks.
    pub position_ticks: f64,
    /// Exact model velocity in velocity units (0.229 rev/min).
    pub velocity_units: f64,
    pub hardware_error: u8,
    /// Bus Watchdog item as stored (0 off, 1..=127 armed, 0xFF tripped).
    pub watchdog: u8,
    pub watchdog_tripped: bool,
    pub return_delay: u8,
    /// Model time the snapshot refers to.
    pub time: Duration,
}

/// Factory-set configuration of one servo of the chain.
#[derive(Debug, Clone)]
pub(crate) struct ServoInit {
    pub id: u8,
    pub baud_index: u8,
    pub return_delay: u8,
    pub angle: f64,
    /// Mechanical stops in ticks (lo, hi), if the joint has them.
    pub stops: Option<(f64, f64)>,
}

/// One simulated servo.
#[derive(Debug, Clone)]
pub(crate) struct Servo {
    mem: [u8; MEMORY_SIZE],
    init: ServoInit,
    /// Model position, ticks.
    pos: f64,
    /// Model velocity, velocity units.
    vel: f64,
    /// Model time.
    t: Duration,
    /// Time of the last instruction packet addressed to this servo.
    last_instruction: Duration,
    watchdog_tripped: bool,
    /// Since when the joint pushes into a mechanical stop.
    push_since: Option<Duration>,
    registered: Option<(u16, Vec<u8>)>,
}

fn put(mem: &mut [u8], a: u16, size: u8, v: i64) {
    let bytes = (v as i32).to_le_bytes();
    mem[a as usize..a as usize + size as usize].copy_from_slice(&bytes[..size as usize]);
}

fn get(mem: &[u8], a: u16, size: u8, signed: bool) -> i64 {
    let s = &mem[a as usize..a as usize + size as usize];
    match (size, signed) {
        (1, false) => s[0] as i64,
        (1, true) => s[0] as i8 as i64,
        (2, false) => u16::from_le_bytes([s[0], s[1]]) as i64,
        (2, true) => i16::from_le_bytes([s[0], s[1]]) as i64,
        (_, false) => u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as i64,
        (_, true) => i32::from_le_bytes([s[0], s[1], s[2], s[3]]) as i64,
    }
}

impl Servo {
    pub fn new(init: ServoInit, now: Duration) -> Self {
        let mut s = Servo {
            mem: [0; MEMORY_SIZE],
            pos: rad_to_ticks(init.angle),
            vel: 0.0,
            t: now,
            last_instruction: now,
            watchdog_tripped: false,
            push_since: None,
            registered: None,
            init,
        };
        s.reset_eeprom(false, false);
        // The OMX chain as ROBOTIS configures it (factory reset restores
        // the true factory values).
        s.mem[addr::ID as usize] = s.init.id;
        s.mem[addr::BAUD_RATE as usize] = s.init.baud_index;
        s.mem[addr::RETURN_DELAY as usize] = s.init.return_delay;
        s.reset_ram(now, &mut Vec::new());
        if let Some((lo, hi)) = s.init.stops {
            s.pos = s.pos.clamp(lo, hi);
        }
        s.sync_present(now);
        s
    }

    /// EEPROM to factory defaults, keeping ID and/or baud rate if asked.
    fn reset_eeprom(&mut self, keep_id: bool, keep_baud: bool) {
        let id = self.mem[addr::ID as usize];
        let baud = self.mem[addr::BAUD_RATE as usize];
        for it in ITEMS.iter().filter(|i| i.addr <= EEPROM_END) {
            put(&mut self.mem, it.addr, it.size, it.default);
        }
        if keep_id {
            self.mem[addr::ID as usize] = id;
        }
        if keep_baud {
            self.mem[addr::BAUD_RATE as usize] = baud;
        }
    }

    /// RAM to power-on defaults: torque off, goals 0, goal position = present.
    fn reset_ram(&mut self, now: Duration, log: &mut Vec<GoalRecord>) {
        let id = self.id();
        for it in ITEMS.iter().filter(|i| i.addr > EEPROM_END) {
            put(&mut self.mem, it.addr, it.size, it.default);
        }
        self.vel = 0.0;
        self.watchdog_tripped = false;
        self.push_since = None;
        self.registered = None;
        let gp = self.pos.round() as i64;
        put(&mut self.mem, addr::GOAL_POSITION, 4, gp);
        log.push(GoalRecord {
            time: now,
            id,
            item: GoalItem::Velocity,
            value: 0,
            applied: true,
            source: GoalSource::Reset,
        });
    }

    pub fn id(&self) -> u8 {
        self.mem[addr::ID as usize]
    }

    fn val(&self, a: u16) -> i64 {
        let it = table::item(a);
        get(&self.mem, a, it.size, it.signed)
    }

    pub fn torque_on(&self) -> bool {
        self.mem[addr::TORQUE_ENABLE as usize] != 0
    }

    pub fn hardware_error(&self) -> u8 {
        self.mem[addr::HARDWARE_ERROR_STATUS as usize]
    }

    pub fn return_delay(&self) -> u8 {
        self.mem[addr::RETURN_DELAY as usize]
    }

    pub fn status_return_level(&self) -> u8 {
        self.mem[addr::STATUS_RETURN_LEVEL as usize]
    }

    /// The alert flag for the status error byte.
    pub fn alert(&self) -> u8 {
        if self.hardware_error() != 0 {
            se::ALERT
        } else {
            0
        }
    }

    pub fn position_rad(&self) -> f64 {
        ticks_to_rad(self.pos)
    }

    /// An instruction packet addressed to this servo arrived (feeds the watchdog).
    pub fn heard(&mut self, now: Duration) {
        self.last_instruction = now.max(self.last_instruction);
    }

    pub fn snapshot(&self) -> ServoSnapshot {
        ServoSnapshot {
            id: self.id(),
            torque_enabled: self.torque_on(),
            operating_mode: self.mem[addr::OPERATING_MODE as usize],
            goal_velocity: self.val(addr::GOAL_VELOCITY) as i32,
            goal_position: self.val(addr::GOAL_POSITION) as i32,
            profile_acceleration: self.val(addr::PROFILE_ACCELERATION) as u32,
            velocity_limit: self.val(addr::VELOCITY_LIMIT) as u32,
            present_position: self.pos.round() as i32,
            present_velocity: self.vel.round() as i32,
            position_ticks: self.pos,
            velocity_units: self.vel,
            hardware_error: self.hardware_error(),
            watchdog: self.mem[addr::BUS_WATCHDOG as usize],
            watchdog_tripped: self.watchdog_tripped,
            return_delay: self.return_delay(),
            time: self.t,
        }
    }

    // ------------------------------------------------------------ access

    /// Read `len` bytes at `a` (after [`advance`](Self::advance)).
    pub fn read(&self, a: u16, len: u16) -> Result<Vec<u8>, u8> {
        let end = a as usize + len as usize;
        if len == 0 || end > MEMORY_SIZE {
            return Err(se::ACCESS);
        }
        Ok(self.mem[a as usize..end].to_vec())
    }

    /// Check a write without applying it; goal items refused are logged.
    pub fn check_write(
        &self,
        a: u16,
        data: &[u8],
        now: Duration,
        log: &mut Vec<GoalRecord>,
    ) -> Result<(), u8> {
        let end = a as usize + data.len();
        if data.is_empty() || end > MEMORY_SIZE {
            return Err(se::ACCESS);
        }
        let mut result = Ok(());
        let mut goals = Vec::new();
        for it in ITEMS
            .iter()
            .filter(|i| (i.addr as usize) < end && i.end() > a)
        {
            if it.addr < a || it.end() as usize > end {
                return Err(se::DATA_LENGTH);
            }
            if it.access == Access::R {
                return Err(se::ACCESS);
            }
            if it.is_eeprom() && self.torque_on() {
                return Err(se::ACCESS);
            }
            let off = (it.addr - a) as usize;
            let v = get(data, off as u16, it.size, it.signed);
            let goal = GoalItem::from_addr(it.addr);
            if let Some(g) = goal {
                goals.push((g, v));
            }
            let r = self.check_value(it, v, data, a);
            if let (Err(e), Ok(())) = (r, &result) {
                result = Err(e);
            }
        }
        if result.is_err() {
            for (item, value) in goals {
                log.push(GoalRecord {
                    time: now,
                    id: self.id(),
                    item,
                    value: value as i32,
                    applied: false,
                    source: GoalSource::Wire,
                });
            }
        }
        result
    }

    fn check_value(&self, it: &table::Item, v: i64, data: &[u8], a: u16) -> Result<(), u8> {
        let in_range = match it.range {
            Range::Any => true,
            Range::Between(lo, hi) => (lo..=hi).contains(&v),
            Range::OneOf(set) => set.contains(&v),
        };
        // Value written in the same packet wins over the stored one.
        let pending = |item_addr: u16| -> i64 {
            let i = table::item(item_addr);
            let end = a as usize + data.len();
            if i.addr >= a && i.end() as usize <= end {
                get(data, i.addr - a, i.size, i.signed)
            } else {
                self.val(item_addr)
            }
        };
        match it.addr {
            addr::BUS_WATCHDOG if self.watchdog_tripped => {
                return if v == 0 { Ok(()) } else { Err(se::DATA_RANGE) };
            }
            addr::GOAL_PWM | addr::GOAL_CURRENT | addr::GOAL_VELOCITY | addr::GOAL_POSITION
                if self.watchdog_tripped =>
            {
                return Err(se::DATA_RANGE);
            }
            addr::TORQUE_ENABLE if v == 1 && self.hardware_error() != 0 => {
                return Err(se::RESULT_FAIL);
            }
            _ => {}
        }
        if !in_range {
            return Err(se::DATA_RANGE);
        }
        match it.addr {
            addr::GOAL_VELOCITY if v.abs() > pending(addr::VELOCITY_LIMIT) => Err(se::DATA_LIMIT),
            addr::GOAL_PWM if v.abs() > pending(addr::PWM_LIMIT) => Err(se::DATA_LIMIT),
            addr::GOAL_CURRENT if v.abs() > pending(addr::CURRENT_LIMIT) => Err(se::DATA_LIMIT),
            addr::GOAL_POSITION
                if self.mem[addr::OPERATING_MODE as usize] == 3
                    && (v > pending(addr::MAX_POSITION_LIMIT)
                        || v < pending(addr::MIN_POSITION_LIMIT)) =>
            {
                Err(se::DATA_LIMIT)
            }
            _ => Ok(()),
        }
    }

    /// Validate and apply a write (after [`advance`](Self::advance)).
    pub fn write(
        &mut self,
        a: u16,
        data: &[u8],
        now: Duration,
        log: &mut Vec<GoalRecord>,
    ) -> Result<(), u8> {
        self.check_write(a, data, now, log)?;
        self.apply_write(a, data, now, log);
        Ok(())
    }

    fn apply_write(&mut self, a: u16, data: &[u8], now: Duration, log: &mut Vec<GoalRecord>) {
        let end = a as usize + data.len();
        let was_torque = self.torque_on();
        for it in ITEMS
            .iter()
            .filter(|i| (i.addr as usize) < end && i.end() > a)
        {
            let off = (it.addr - a) as usize;
            self.mem[it.addr as usize..it.end() as usize]
                .copy_from_slice(&data[off..off + it.size as usize]);
            if let Some(item) = GoalItem::from_addr(it.addr) {
                log.push(GoalRecord {
                    time: now,
                    id: self.id(),
                    item,
                    value: get(data, off as u16, it.size, it.signed) as i32,
                    applied: true,
                    source: GoalSource::Wire,
                });
            }
            if it.addr == addr::BUS_WATCHDOG && data[off] == 0 {
                self.watchdog_tripped = false;
            }
        }
        if was_torque != self.torque_on() {
            self.vel = 0.0;
            self.push_since = None;
            if self.torque_on() {
                // Like the real servo: Goal Position follows Present Position
                // when torque comes on, so position mode does not jump.
                let p = self.pos.round() as i64;
                put(&mut self.mem, addr::GOAL_POSITION, 4, p);
            }
        }
        self.settle_instant();
        self.sync_present(now);
    }

    /// Reg write: validate now, apply on Action.
    pub fn reg_write(
        &mut self,
        a: u16,
        data: &[u8],
        now: Duration,
        log: &mut Vec<GoalRecord>,
    ) -> Result<(), u8> {
        self.check_write(a, data, now, log)?;
        self.registered = Some((a, data.to_vec()));
        self.mem[addr::REGISTERED_INSTRUCTION as usize] = 1;
        Ok(())
    }

    /// Action: run the registered write.
    pub fn action(&mut self, now: Duration, log: &mut Vec<GoalRecord>) -> Result<(), u8> {
        let Some((a, data)) = self.registered.take() else {
            return Err(se::INSTRUCTION);
        };
        self.mem[addr::REGISTERED_INSTRUCTION as usize] = 0;
        self.write(a, &data, now, log)
    }

    /// Reboot: RAM to defaults, hardware error and watchdog trip cleared.
    pub fn reboot(&mut self, now: Duration, log: &mut Vec<GoalRecord>) {
        self.reset_ram(now, log);
        self.last_instruction = now;
        self.sync_present(now);
    }

    /// Factory reset (0xFF all, 0x01 all but ID, 0x02 all but ID and baud).
    pub fn factory_reset(&mut self, option: u8, now: Duration, log: &mut Vec<GoalRecord>) {
        let (keep_id, keep_baud) = match option {
            0x01 => (true, false),
            0x02 => (true, true),
            _ => (false, false),
        };
        self.reset_eeprom(keep_id, keep_baud);
        self.reboot(now, log);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo(angle: f64) -> Servo {
        Servo::new(
            ServoInit {
                id: 12,
                baud_index: 3,
                return_delay: 0,
                angle,
                stops: Some((rad_to_ticks(-1.5), rad_to_ticks(1.5))),
            },
            Duration::ZERO,
        )
    }

    fn w(s: &mut Servo, a: u16, v: i32, size: usize, now: Duration) -> Result<(), u8> {
        let mut log = Vec::new();
        s.write(a, &v.to_le_bytes()[..size], now, &mut log)
    }

    #[test]
    fn reversing_ramp_still_hits_the_stop() {
        // Moving up at +60 just below the upper stop when the goal flips to
        // −60 with a ramp: the turning point lies beyond the stop although
        // the ramp ends below it. One advance over the whole ramp must still
        // find the hit.
        let mut s = servo(1.45);
        let z = Duration::ZERO;
        w(&mut s, addr::OPERATING_MODE, 1, 1, z).unwrap();
        w(&mut s, addr::TORQUE_ENABLE, 1, 1, z).unwrap();
        w(&mut s, addr::GOAL_VELOCITY, 60, 4, z).unwrap();
        w(&mut s, addr::PROFILE_ACCELERATION, 30, 4, z).unwrap();
        w(&mut s, addr::GOAL_VELOCITY, -60, 4, z).unwrap();
        let k = TICKS_PER_S_PER_VEL_UNIT;
        let a = 30.0 * VEL_UNITS_PER_S_PER_ACCEL_UNIT;
        let gap = rad_to_ticks(1.5) - rad_to_ticks(1.45);
        // gap = k (60 t − a t²/2): first root.
        let t_hit = (60.0 - (3600.0 - 2.0 * a * gap / k).sqrt()) / a;
        let end = 0.3;
        let rest = end - t_hit;
        let t_ramp = 60.0 / a;
        assert!(rest > t_ramp);
        let expected = rad_to_ticks(1.5) - k * (60.0 * t_ramp / 2.0 + 60.0 * (rest - t_ramp));
        let mut log = Vec::new();
        s.advance(Duration::from_secs_f64(end), &mut log);
        assert!((s.pos - expected).abs() < 1e-3, "{} vs {expected}", s.pos);
        assert_eq!(s.vel, -60.0);
    }

    #[test]
    fn lower_stop_and_overload_timing() {
        let mut s = servo(-1.4);
        let z = Duration::ZERO;
        w(&mut s, addr::OPERATING_MODE, 1, 1, z).unwrap();
        w(&mut s, addr::TORQUE_ENABLE, 1, 1, z).unwrap();
        w(&mut s, addr::GOAL_VELOCITY, -200, 4, z).unwrap();
        let hit = (rad_to_ticks(-1.4) - rad_to_ticks(-1.5)) / (200.0 * TICKS_PER_S_PER_VEL_UNIT);
        let mut log = Vec::new();
        s.advance(Duration::from_secs_f64(hit + 0.999), &mut log);
        assert_eq!(s.pos, rad_to_ticks(-1.5));
        assert_eq!(s.hardware_error(), 0);
        s.advance(Duration::from_secs_f64(hit + 1.001), &mut log);
        assert_eq!(s.hardware_error(), hw_error::OVERLOAD);
        assert!(!s.torque_on());
    }

    #[test]
    fn units() {
        // 0.229 rev/min per unit ≈ 0.02398 rad/s (DESIGN.md).
        let rad_s = TICKS_PER_S_PER_VEL_UNIT / TICKS_PER_RAD;
        assert!((rad_s - 0.023981).abs() < 1e-5, "{rad_s}");
        assert_eq!(rad_to_ticks(0.0), 2048.0);
        assert!((rad_to_ticks(std::f64::consts::PI) - 4096.0).abs() < 1e-9);
    }
}
