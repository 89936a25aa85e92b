//! The XM430-W350 control table (e-Manual, firmware 46): address, size,
//! access, factory default and accepted range of every item the mock knows.
//!
//! Addresses 0..=63 are EEPROM (writable only with torque off), the rest RAM.
//! Bytes between items are reserved: they read as 0 and writes to them are
//! ignored, as on the real servo.

/// Model number of the XM430-W350.
pub const MODEL_NUMBER: u16 = 1020;
/// Firmware version the mock reports.
pub const FIRMWARE_VERSION: u8 = 46;
/// Size of the mock's control table memory (through Indirect Data 28).
pub const MEMORY_SIZE: usize = 228;
/// Last EEPROM address.
pub const EEPROM_END: u16 = 63;

/// Item addresses used by the model.
pub mod addr {
    pub const MODEL_NUMBER: u16 = 0;
    pub const MODEL_INFORMATION: u16 = 2;
    pub const FIRMWARE_VERSION: u16 = 6;
    pub const ID: u16 = 7;
    pub const BAUD_RATE: u16 = 8;
    pub const RETURN_DELAY: u16 = 9;
    pub const DRIVE_MODE: u16 = 10;
    pub const OPERATING_MODE: u16 = 11;
    pub const SECONDARY_ID: u16 = 12;
    pub const PROTOCOL_TYPE: u16 = 13;
    pub const HOMING_OFFSET: u16 = 20;
    pub const MOVING_THRESHOLD: u16 = 24;
    pub const TEMPERATURE_LIMIT: u16 = 31;
    pub const MAX_VOLTAGE_LIMIT: u16 = 32;
    pub const MIN_VOLTAGE_LIMIT: u16 = 34;
    pub const PWM_LIMIT: u16 = 36;
    pub const CURRENT_LIMIT: u16 = 38;
    pub const VELOCITY_LIMIT: u16 = 44;
    pub const MAX_POSITION_LIMIT: u16 = 48;
    pub const MIN_POSITION_LIMIT: u16 = 52;
    pub const STARTUP_CONFIGURATION: u16 = 60;
    pub const SHUTDOWN: u16 = 63;
    pub const TORQUE_ENABLE: u16 = 64;
    pub const LED: u16 = 65;
    pub const STATUS_RETURN_LEVEL: u16 = 68;
    pub const REGISTERED_INSTRUCTION: u16 = 69;
    pub const HARDWARE_ERROR_STATUS: u16 = 70;
    pub const VELOCITY_I_GAIN: u16 = 76;
    pub const VELOCITY_P_GAIN: u16 = 78;
    pub const POSITION_D_GAIN: u16 = 80;
    pub const POSITION_I_GAIN: u16 = 82;
    pub const POSITION_P_GAIN: u16 = 84;
    pub const FEEDFORWARD_2ND_GAIN: u16 = 88;
    pub const FEEDFORWARD_1ST_GAIN: u16 = 90;
    pub const BUS_WATCHDOG: u16 = 98;
    pub const GOAL_PWM: u16 = 100;
    pub const GOAL_CURRENT: u16 = 102;
    pub const GOAL_VELOCITY: u16 = 104;
    pub const PROFILE_ACCELERATION: u16 = 108;
    pub const PROFILE_VELOCITY: u16 = 112;
    pub const GOAL_POSITION: u16 = 116;
    pub const REALTIME_TICK: u16 = 120;
    pub const MOVING: u16 = 122;
    pub const MOVING_STATUS: u16 = 123;
    pub const PRESENT_PWM: u16 = 124;
    pub const PRESENT_CURRENT: u16 = 126;
    pub const PRESENT_VELOCITY: u16 = 128;
    pub const PRESENT_POSITION: u16 = 132;
    pub const VELOCITY_TRAJECTORY: u16 = 136;
    pub const POSITION_TRAJECTORY: u16 = 140;
    pub const PRESENT_INPUT_VOLTAGE: u16 = 144;
    pub const PRESENT_TEMPERATURE: u16 = 146;
    pub const BACKUP_READY: u16 = 147;
    pub const INDIRECT_ADDRESS_1: u16 = 168;
    pub const INDIRECT_DATA_1: u16 = 224;
}

/// Read-only or read-write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    R,
    RW,
}

/// How a write's value is checked before it is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Range {
    /// Any value of the item's size.
    Any,
    /// Inclusive bounds (signed interpretation for signed items).
    Between(i64, i64),
    /// One of a fixed set (e.g. operating modes).
    OneOf(&'static [i64]),
}

/// One control-table item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Item {
    pub name: &'static str,
    pub addr: u16,
    pub size: u8,
    pub access: Access,
    pub signed: bool,
    /// Factory default (what factory reset / reboot restore).
    pub default: i64,
    pub range: Range,
}

impl Item {
    pub fn is_eeprom(&self) -> bool {
        self.addr <= EEPROM_END
    }
    /// One past the last byte.
    pub fn end(&self) -> u16 {
        self.addr + self.size as u16
    }
}

const fn it(
    name: &'static str,
    addr: u16,
    size: u8,
    access: Access,
    signed: bool,
    default: i64,
    range: Range,
) -> Item {
    Item {
        name,
        addr,
        size,
        access,
        signed,
        default,
        range,
    }
}

use Access::{R, RW};
use Range::{Any, Between, OneOf};

/// Every item of the XM430-W350 control table the mock implements, in
/// address order. Goal items' ranges are only the static ones; the dynamic
/// limits (Velocity Limit, position limits) are checked by the servo model.
#[rustfmt::skip]
pub const ITEMS: &[Item] = &[
    it("Model Number", 0, 2, R, false, MODEL_NUMBER as i64, Any),
    it("Model Information", 2, 4, R, false, 0, Any),
    it("Firmware Version", 6, 1, R, false, FIRMWARE_VERSION as i64, Any),
    it("ID", 7, 1, RW, false, 1, Between(0, 252)),
    it("Baud Rate", 8, 1, RW, false, 1, Between(0, 7)),
    it("Return Delay Time", 9, 1, RW, false, 250, Between(0, 254)),
    it("Drive Mode", 10, 1, RW, false, 0, Between(0, 13)),
    it("Operating Mode", 11, 1, RW, false, 3, OneOf(&[0, 1, 3, 4, 5, 16])),
    it("Secondary ID", 12, 1, RW, false, 255, Between(0, 255)),
    it("Protocol Type", 13, 1, RW, false, 2, OneOf(&[1, 2])),
    it("Homing Offset", 20, 4, RW, true, 0, Between(-1_044_479, 1_044_479)),
    it("Moving Threshold", 24, 4, RW, false, 10, Between(0, 1023)),
    it("Temperature Limit", 31, 1, RW, false, 80, Between(0, 100)),
    it("Max Voltage Limit", 32, 2, RW, false, 160, Between(60, 160)),
    it("Min Voltage Limit", 34, 2, RW, false, 95, Between(60, 160)),
    it("PWM Limit", 36, 2, RW, false, 885, Between(0, 885)),
    it("Current Limit", 38, 2, RW, false, 1193, Between(0, 1193)),
    it("Velocity Limit", 44, 4, RW, false, 200, Between(0, 1023)),
    it("Max Position Limit", 48, 4, RW, false, 4095, Between(0, 4095)),
    it("Min Position Limit", 52, 4, RW, false, 0, Between(0, 4095)),
    it("Startup Configuration", 60, 1, RW, false, 0, Between(0, 3)),
    it("Shutdown", 63, 1, RW, false, 52, Between(0, 255)),
    it("Torque Enable", 64, 1, RW, false, 0, Between(0, 1)),
    it("LED", 65, 1, RW, false, 0, Between(0, 1)),
    it("Status Return Level", 68, 1, RW, false, 2, Between(0, 2)),
    it("Registered Instruction", 69, 1, R, false, 0, Any),
    it("Hardware Error Status", 70, 1, R, false, 0, Any),
    it("Velocity I Gain", 76, 2, RW, false, 1920, Between(0, 16383)),
    it("Velocity P Gain", 78, 2, RW, false, 100, Between(0, 16383)),
    it("Position D Gain", 80, 2, RW, false, 0, Between(0, 16383)),
    it("Position I Gain", 82, 2, RW, false, 0, Between(0, 16383)),
    it("Position P Gain", 84, 2, RW, false, 800, Between(0, 16383)),
    it("Feedforward 2nd Gain", 88, 2, RW, false, 0, Between(0, 16383)),
    it("Feedforward 1st Gain", 90, 2, RW, false, 0, Between(0, 16383)),
    it("Bus Watchdog", 98, 1, RW, true, 0, Between(0, 127)),
    it("Goal PWM", 100, 2, RW, true, 0, Between(-885, 885)),
    it("Goal Current", 102, 2, RW, true, 0, Between(-1193, 1193)),
    it("Goal Velocity", 104, 4, RW, true, 0, Between(-1023, 1023)),
    it("Profile Acceleration", 108, 4, RW, false, 0, Between(0, 32767)),
    it("Profile Velocity", 112, 4, RW, false, 0, Between(0, 32767)),
    it("Goal Position", 116, 4, RW, true, 0, Between(-1_048_575, 1_048_575)),
    it("Realtime Tick", 120, 2, R, false, 0, Any),
    it("Moving", 122, 1, R, false, 0, Any),
    it("Moving Status", 123, 1, R, false, 0, Any),
    it("Present PWM", 124, 2, R, true, 0, Any),
    it("Present Current", 126, 2, R, true, 0, Any),
    it("Present Velocity", 128, 4, R, true, 0, Any),
    it("Present Position", 132, 4, R, true, 0, Any),
    it("Velocity Trajectory", 136, 4, R, true, 0, Any),
    it("Position Trajectory", 140, 4, R, true, 0, Any),
    it("Present Input Voltage", 144, 2, R, false, 120, Any),
    it("Present Temperature", 146, 1, R, false, 32, Any),
    it("Backup Ready", 147, 1, R, false, 0, Any),
];

/// The item containing byte `addr`, if any.
pub fn item_at(addr: u16) -> Option<&'static Item> {
    ITEMS.iter().find(|i| i.addr <= addr && addr < i.end())
}

/// The item starting exactly at `addr`.
pub fn item(addr: u16) -> &'static Item {
    ITEMS
        .iter()
        .find(|i| i.addr == addr)
        .expect("control-table address constant without an ITEMS entry")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_sorted_and_disjoint() {
        for w in ITEMS.windows(2) {
            assert!(
                w[0].end() <= w[1].addr,
                "{} overlaps {}",
                w[0].name,
                w[1].name
            );
        }
        assert!(ITEMS.last().unwrap().end() as usize <= MEMORY_SIZE);
    }

    #[test]
    fn eeprom_split() {
        assert!(item(addr::VELOCITY_LIMIT).is_eeprom());
        assert!(item(addr::SHUTDOWN).is_eeprom());
        assert!(!item(addr::TORQUE_ENABLE).is_eeprom());
        assert_eq!(item_at(134).unwrap().name, "Present Position");
        assert!(item_at(14).is_none());
    }
}
