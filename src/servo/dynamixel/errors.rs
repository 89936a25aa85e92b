//! `dynamixel2`'s errors as [`BusError`]s that name the servo, and the
//! operator's wording of a failed start-up transfer.

use dynamixel2::{ReadError, TransferError, WriteError};

use crate::servo::BusError;
use crate::servo::control_table as ct;

/// The alert bit in a status reply → [`BusError::Status`].
pub(super) fn check_alert(id: u8, alert: bool) -> Result<(), BusError> {
    if alert {
        Err(BusError::Status {
            id,
            code: 0x80,
            hardware_alert: true,
        })
    } else {
        Ok(())
    }
}

pub(super) fn write_to_bus_error(e: WriteError) -> BusError {
    match e {
        WriteError::Write(io) | WriteError::DiscardBuffer(io) => BusError::Io(io),
        WriteError::BufferTooSmall(b) => BusError::Io(std::io::Error::other(format!(
            "instruction of {} bytes does not fit the {}-byte write buffer",
            b.required_size, b.total_size
        ))),
    }
}

pub(super) fn read_to_bus_error(id: u8, e: ReadError) -> BusError {
    match e {
        ReadError::Io(io) if io.kind() == std::io::ErrorKind::TimedOut => BusError::Timeout { id },
        ReadError::Io(io) => BusError::Io(io),
        ReadError::InvalidMessage(m) => BusError::Protocol {
            id,
            reason: m.to_string(),
        },
        ReadError::BufferFull(b) => BusError::Protocol {
            id,
            reason: format!("reply larger than the {}-byte read buffer", b.total_size),
        },
        ReadError::MotorError(m) => BusError::Status {
            id,
            code: m.raw,
            hardware_alert: m.alert(),
        },
    }
}

pub(super) fn transfer_to_bus_error(id: u8, e: TransferError) -> BusError {
    match e {
        TransferError::WriteError(w) => write_to_bus_error(w),
        TransferError::ReadError(r) => read_to_bus_error(id, r),
    }
}

/// Human-readable start-up failure reason.
pub(super) fn describe_transfer(e: &TransferError) -> String {
    match e {
        TransferError::ReadError(ReadError::Io(io))
            if io.kind() == std::io::ErrorKind::TimedOut =>
        {
            "no reply (timeout): servo missing, wrong id or baud rate".into()
        }
        TransferError::ReadError(ReadError::MotorError(m)) => format!(
            "status error {:#04x}: {}{}",
            m.raw,
            ct::describe_status_error(m.error_number()),
            if m.alert() { " (hardware alert)" } else { "" }
        ),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn read_errors_map_to_named_variants() {
        let timeout = ReadError::Io(std::io::ErrorKind::TimedOut.into());
        assert!(matches!(
            read_to_bus_error(12, timeout),
            BusError::Timeout { id: 12 }
        ));
        let motor = ReadError::MotorError(dynamixel2::MotorError { raw: 0x87 });
        assert!(matches!(
            read_to_bus_error(13, motor),
            BusError::Status {
                id: 13,
                code: 0x87,
                hardware_alert: true
            }
        ));
        let crc = ReadError::InvalidMessage(dynamixel2::InvalidMessage::InvalidChecksum(
            dynamixel2::InvalidChecksum {
                message: 1,
                computed: 2,
            },
        ));
        assert!(matches!(
            read_to_bus_error(14, crc),
            BusError::Protocol { id: 14, .. }
        ));
    }
}
