//! XM430-W350-T control table (Protocol 2.0), the subset the daemon uses.
//!
//! Addresses and sizes from the ROBOTIS e-Manual (and DESIGN.md). EEPROM
//! (addresses ≤ 63) is writable only with torque off; a write with torque on
//! is refused with Access Error (0x07).

/// Model number the start-up check expects (XM430-W350).
pub const MODEL_XM430_W350: u16 = 1020;

/// Model Number (2 B, EEPROM, read-only).
pub const MODEL_NUMBER: u16 = 0;
/// Return Delay Time (1 B, EEPROM, 2 µs units).
pub const RETURN_DELAY_TIME: u16 = 9;
/// Drive Mode (1 B, EEPROM): bit 0 reverse direction, bit 2 time-based profile.
pub const DRIVE_MODE: u16 = 10;
/// Operating Mode (1 B, EEPROM).
pub const OPERATING_MODE: u16 = 11;
/// Velocity Limit (4 B, EEPROM, 0.229 rev/min units; goals beyond it are refused).
pub const VELOCITY_LIMIT: u16 = 44;
/// Torque Enable (1 B, RAM).
pub const TORQUE_ENABLE: u16 = 64;
/// Hardware Error Status (1 B, RAM, read-only).
pub const HARDWARE_ERROR_STATUS: u16 = 70;
/// Bus Watchdog (1 B, RAM, 20 ms units; 0 off and clears a trip; −1 tripped).
pub const BUS_WATCHDOG: u16 = 98;
/// Goal Velocity (4 B signed, RAM, 0.229 rev/min units).
pub const GOAL_VELOCITY: u16 = 104;
/// Goal Position (4 B signed, RAM, ticks).
pub const GOAL_POSITION: u16 = 116;
/// Present Velocity (4 B signed, RAM). Followed by Present Position at 132,
/// so one 8-byte read at 128 gets both.
pub const PRESENT_VELOCITY: u16 = 128;
/// Present Position (4 B signed, RAM, ticks, multi-turn in velocity mode).
pub const PRESENT_POSITION: u16 = 132;
/// Present Input Voltage (2 B, RAM, 0.1 V units).
pub const PRESENT_INPUT_VOLTAGE: u16 = 144;
/// Present Temperature (1 B, RAM, °C).
pub const PRESENT_TEMPERATURE: u16 = 146;

/// Operating Mode value: velocity control.
pub const MODE_VELOCITY: u8 = 1;
/// Operating Mode value: current-based position control (the gripper).
pub const MODE_CURRENT_BASED_POSITION: u8 = 5;

/// Bus Watchdog register unit.
pub const BUS_WATCHDOG_UNIT_MS: u32 = 20;
/// Largest Bus Watchdog register value (1..=127 arms it).
pub const BUS_WATCHDOG_MAX: u32 = 127;
/// Return Delay Time register unit.
pub const RETURN_DELAY_UNIT_US: u32 = 2;
/// Largest Return Delay Time register value.
pub const RETURN_DELAY_MAX: u32 = 254;

/// Hardware Error Status bits, for readable reports.
pub const HW_ERROR_BITS: [(u8, &str); 5] = [
    (0x01, "input voltage"),
    (0x04, "overheating"),
    (0x08, "motor encoder"),
    (0x10, "electrical shock"),
    (0x20, "overload"),
];

/// Describe Hardware Error Status bits, e.g. `"overheating|overload"`.
pub fn describe_hardware_error(bits: u8) -> String {
    let names: Vec<&str> = HW_ERROR_BITS
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| *n)
        .collect();
    if names.is_empty() {
        format!("{bits:#04x}")
    } else {
        format!("{bits:#04x} ({})", names.join("|"))
    }
}

/// Describe a status packet error number (the low 7 bits of the error field).
pub fn describe_status_error(number: u8) -> &'static str {
    match number {
        0 => "no error",
        1 => "result fail",
        2 => "instruction error",
        3 => "CRC error",
        4 => "data range error",
        5 => "data length error",
        6 => "data limit error",
        7 => "access error",
        _ => "unknown error",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn present_velocity_and_position_are_contiguous() {
        // The per-cycle read relies on one 8-byte read covering both.
        assert_eq!(PRESENT_VELOCITY + 4, PRESENT_POSITION);
    }

    #[test]
    fn describes_errors() {
        assert_eq!(describe_hardware_error(0x24), "0x24 (overheating|overload)");
        assert_eq!(describe_hardware_error(0x40), "0x40");
        assert_eq!(describe_status_error(7), "access error");
        assert_eq!(describe_status_error(99), "unknown error");
    }
}
