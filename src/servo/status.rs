//! Deadline-bounded reader of Protocol 2.0 status packets.
//!
//! Why not `dynamixel2::Bus::read_status_response_deadline`: its
//! byte-unstuffing in 0.9.1 (`bytestuff::unstuff_inplace`) resets its match
//! state on a mismatch without re-checking the byte, so `FF FF FF FD FD`
//! (stuffed `FF FF FF FD`) is not unstuffed. That sequence is ordinary in a
//! Present Velocity + Present Position reply: a small negative velocity
//! (`xx FF FF FF`) followed by a position whose low byte is `FD` — about
//! one reply in 256 while a joint turns backwards — and the reply then has
//! one byte too many. It also drops the frame's id on a CRC error, so the
//! servo to blame could only be guessed. This reader works on its own handle
//! of the same port (`try_clone`), parses with a correct unstuffer, and keeps
//! the claimed id of a corrupt frame. Instructions still go out through
//! `dynamixel2::Bus::write_instruction` (which also flushes the input).

use std::io::ErrorKind;
use std::time::Instant;

use dynamixel2::serial2::SerialPort;

const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// Status instruction byte.
const STATUS: u8 = 0x55;
/// Smallest length field of a status packet: instruction, error, CRC.
const MIN_LEN_FIELD: usize = 4;

/// One decoded status packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status<'a> {
    /// Packet id (the servo that answered).
    pub id: u8,
    /// Error field (bit 7: hardware alert; bits 0–6: error number).
    pub error: u8,
    /// Parameters, unstuffed.
    pub params: &'a [u8],
}

/// Why no status packet came.
#[derive(Debug)]
pub enum StatusError {
    /// Nothing (complete) arrived before the deadline.
    Timeout,
    /// A complete frame whose CRC did not match; `id` is what it claimed.
    Crc {
        /// Id byte of the corrupt frame.
        id: u8,
    },
    /// A complete, CRC-valid frame that is not a status packet.
    NotStatus {
        /// Id byte.
        id: u8,
        /// Instruction byte found.
        instruction: u8,
    },
    /// The port failed.
    Io(std::io::Error),
}

/// Reads status packets from a port handle into its own buffer.
#[derive(Debug)]
pub struct StatusReader {
    port: SerialPort,
    buf: Vec<u8>,
    len: usize,
    /// Bytes at the front already handed out (dropped on the next call).
    used: usize,
    params: Vec<u8>,
}

impl StatusReader {
    /// Wrap a handle (a `try_clone` of the bus's port). `capacity` bounds
    /// one packet: a longer one is skipped as garbage.
    pub fn new(port: SerialPort, capacity: usize) -> Self {
        Self {
            port,
            buf: vec![0; capacity],
            len: 0,
            used: 0,
            params: Vec::with_capacity(capacity),
        }
    }

    /// Forget buffered bytes (call before sending an instruction; the
    /// instruction write flushes the kernel side).
    pub fn clear(&mut self) {
        self.len = 0;
        self.used = 0;
    }

    /// Read and discard until the line has been quiet for `quiet` (the
    /// port's timeout granularity is 1 ms) or `max` has passed. After a
    /// failed transaction, replies may still be in flight (a late servo, or
    /// the mock still pacing out its answers); without this they would be
    /// taken as answers to the next request, one transaction behind for
    /// good. Returns the number of bytes discarded.
    pub fn drain_until_quiet(
        &mut self,
        quiet: std::time::Duration,
        max: std::time::Duration,
    ) -> usize {
        self.clear();
        let end = Instant::now() + max;
        let mut dropped = 0;
        let mut scratch = [0u8; 256];
        while Instant::now() < end {
            if self.port.set_read_timeout(quiet).is_err() {
                break;
            }
            match self.port.read(&mut scratch) {
                Ok(0) => break,
                Ok(n) => dropped += n,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => break, // timed out: quiet
            }
        }
        dropped
    }

    fn consume(&mut self, n: usize) {
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }

    /// The next status packet, waiting at most until `deadline`.
    pub fn next(&mut self, deadline: Instant) -> Result<Status<'_>, StatusError> {
        if self.used > 0 {
            self.consume(self.used);
            self.used = 0;
        }
        loop {
            // Drop garbage before a header, keeping a partial header at the end.
            let start = find_header(&self.buf[..self.len]);
            if start > 0 {
                self.consume(start);
            }
            if self.len >= 7 {
                let id = self.buf[4];
                let len_field = usize::from(u16::from_le_bytes([self.buf[5], self.buf[6]]));
                let total = 7 + len_field;
                if len_field < MIN_LEN_FIELD || total > self.buf.len() {
                    // Not a real header (or absurd): skip its first byte.
                    self.consume(1);
                    continue;
                }
                if self.len >= total {
                    let crc_rx = u16::from_le_bytes([self.buf[total - 2], self.buf[total - 1]]);
                    let crc = crc16(&self.buf[..total - 2]);
                    if crc != crc_rx {
                        self.consume(total);
                        return Err(StatusError::Crc { id });
                    }
                    let instruction = self.buf[7];
                    if instruction != STATUS {
                        self.consume(total);
                        return Err(StatusError::NotStatus { id, instruction });
                    }
                    // Stuffing covers instruction..params; unstuff from the
                    // instruction byte so a pattern starting there is seen.
                    unstuff_into(&self.buf[7..total - 2], &mut self.params);
                    self.used = total;
                    return Ok(Status {
                        id,
                        error: self.params[1],
                        params: &self.params[2..],
                    });
                }
            }
            let Some(left) = deadline.checked_duration_since(Instant::now()) else {
                return Err(StatusError::Timeout);
            };
            if left.is_zero() {
                return Err(StatusError::Timeout);
            }
            self.port.set_read_timeout(left).map_err(StatusError::Io)?;
            match self.port.read(&mut self.buf[self.len..]) {
                Ok(n) => self.len += n,
                // The port's poll timeout has millisecond granularity and may
                // wake early: the deadline check at the loop top decides.
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(StatusError::Io(e)),
            }
        }
    }
}

/// Index of the first possible header (a partial one at the end counts).
fn find_header(buf: &[u8]) -> usize {
    (0..buf.len())
        .find(|&i| {
            let n = HEADER.len().min(buf.len() - i);
            buf[i..i + n] == HEADER[..n]
        })
        .unwrap_or(buf.len())
}

/// Undo byte stuffing: every `FF FF FD` is followed by a stuffing `FD`.
pub fn unstuff_into(stuffed: &[u8], out: &mut Vec<u8>) {
    out.clear();
    let mut i = 0;
    while i < stuffed.len() {
        out.push(stuffed[i]);
        let n = out.len();
        if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] && stuffed.get(i + 1) == Some(&0xFD) {
            i += 1;
        }
        i += 1;
    }
}

/// CRC-16 (polynomial 0x8005, init 0) of Protocol 2.0.
pub fn crc16(data: &[u8]) -> u16 {
    dynamixel2::checksum::calculate_checksum(0, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unstuffs_after_a_run_of_ff() {
        // The sequence dynamixel2 0.9.1 gets wrong.
        let mut out = Vec::new();
        unstuff_into(
            &[0xE4, 0xFF, 0xFF, 0xFF, 0xFD, 0xFD, 0x08, 0x00, 0x00],
            &mut out,
        );
        assert_eq!(out, [0xE4, 0xFF, 0xFF, 0xFF, 0xFD, 0x08, 0x00, 0x00]);
        unstuff_into(&[0xFF, 0xFF, 0xFD, 0xFD, 0xFD, 0x01], &mut out);
        assert_eq!(out, [0xFF, 0xFF, 0xFD, 0xFD, 0x01]);
        unstuff_into(&[0x01, 0xFF, 0xFD, 0xFD], &mut out);
        assert_eq!(out, [0x01, 0xFF, 0xFD, 0xFD]);
    }

    #[test]
    fn crc_matches_emanual_vector() {
        // e-Manual ping status: model 1030, firmware 38.
        let pkt = [
            0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26,
        ];
        assert_eq!(crc16(&pkt), 0x5D65);
    }

    #[test]
    fn finds_headers() {
        assert_eq!(find_header(&[1, 2, 0xFF, 0xFF, 0xFD, 0x00, 7]), 2);
        assert_eq!(find_header(&[1, 2, 0xFF, 0xFF]), 2);
        assert_eq!(find_header(&[1, 2, 3]), 3);
    }
}
