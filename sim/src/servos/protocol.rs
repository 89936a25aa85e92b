//! Dynamixel Protocol 2.0 framing: CRC-16, byte stuffing, packet encoding and
//! a streaming parser.
//!
//! Wire format (ROBOTIS e-Manual, "Protocol 2.0"):
//! `FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAM… | CRC_L CRC_H`, where LEN
//! counts INST, the (stuffed) parameters and the two CRC bytes, and the CRC
//! covers everything from the header up to the last parameter byte *after*
//! stuffing. Stuffing inserts `FD` after every `FF FF FD` inside the
//! instruction/parameter body so the header can never appear inside a packet.
//!
//! Both directions live here (instruction and status packets share the
//! framing), so the mock's tests can act as a client with the same code.

/// Packet header (including the reserved byte).
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// Broadcast id: every servo executes, only ping / sync read / bulk read are answered.
pub const BROADCAST_ID: u8 = 0xFE;
/// Instruction byte of a status packet.
pub const STATUS_INSTRUCTION: u8 = 0x55;
/// Largest LEN field the parser accepts. The XM430's receive buffer is far
/// smaller; anything bigger is treated as a corrupt header so the parser
/// resynchronises instead of waiting for 64 KiB that never come.
pub const MAX_LEN_FIELD: usize = 1024;

/// Instruction codes (e-Manual, Protocol 2.0 "Instruction").
pub mod inst {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const REG_WRITE: u8 = 0x04;
    pub const ACTION: u8 = 0x05;
    pub const FACTORY_RESET: u8 = 0x06;
    pub const REBOOT: u8 = 0x08;
    pub const CLEAR: u8 = 0x10;
    pub const SYNC_READ: u8 = 0x82;
    pub const SYNC_WRITE: u8 = 0x83;
    pub const BULK_READ: u8 = 0x92;
    pub const BULK_WRITE: u8 = 0x93;
}

/// Status packet error field values (low 7 bits) and the alert flag.
pub mod status_error {
    pub const RESULT_FAIL: u8 = 0x01;
    pub const INSTRUCTION: u8 = 0x02;
    pub const CRC: u8 = 0x03;
    pub const DATA_RANGE: u8 = 0x04;
    pub const DATA_LENGTH: u8 = 0x05;
    pub const DATA_LIMIT: u8 = 0x06;
    pub const ACCESS: u8 = 0x07;
    /// Set when the servo has a latched hardware error (read it at address 70).
    pub const ALERT: u8 = 0x80;
}

const fn make_crc_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

/// The ROBOTIS CRC table (CRC-16, polynomial 0x8005, MSB first, init 0),
/// generated at compile time; the unit tests check entries against the
/// table printed in the e-Manual.
pub const CRC_TABLE: [u16; 256] = make_crc_table();

/// CRC-16 as the e-Manual's `update_crc(0, data, len)`.
pub fn crc16(data: &[u8]) -> u16 {
    data.iter().fold(0u16, |crc, &b| {
        let idx = ((crc >> 8) as u8 ^ b) as usize;
        (crc << 8) ^ CRC_TABLE[idx]
    })
}

/// Byte-stuff a packet body: `FF FF FD` → `FF FF FD FD`.
pub fn stuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + body.len() / 3);
    for &b in body {
        out.push(b);
        let n = out.len();
        if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] {
            out.push(0xFD);
        }
    }
    out
}

/// Undo [`stuff`]: drop the `FD` that follows every `FF FF FD`.
pub fn unstuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        out.push(body[i]);
        let n = out.len();
        if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] && body.get(i + 1) == Some(&0xFD) {
            i += 1; // skip the stuffing byte
        }
        i += 1;
    }
    out
}

/// Encode a packet: header, id, length, stuffed `instruction ++ params`, CRC.
pub fn encode(id: u8, instruction: u8, params: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(params.len() + 1);
    body.push(instruction);
    body.extend_from_slice(params);
    let body = stuff(&body);
    let len = (body.len() + 2) as u16;
    let mut out = Vec::with_capacity(body.len() + 9);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(&body);
    let crc = crc16(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Encode an instruction packet.
pub fn encode_instruction(id: u8, instruction: u8, params: &[u8]) -> Vec<u8> {
    encode(id, instruction, params)
}

/// Encode a status packet (`0x55`, error byte, parameters).
pub fn encode_status(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
    let mut p = Vec::with_capacity(params.len() + 1);
    p.push(error);
    p.extend_from_slice(params);
    encode(id, STATUS_INSTRUCTION, &p)
}

/// A decoded packet (either direction), parameters already unstuffed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    pub id: u8,
    pub instruction: u8,
    pub params: Vec<u8>,
}

impl Packet {
    /// For a status packet: the error byte.
    pub fn status_error(&self) -> Option<u8> {
        (self.instruction == STATUS_INSTRUCTION)
            .then(|| self.params.first().copied())
            .flatten()
    }
    /// For a status packet: the data after the error byte.
    pub fn status_data(&self) -> &[u8] {
        if self.instruction == STATUS_INSTRUCTION && !self.params.is_empty() {
            &self.params[1..]
        } else {
            &[]
        }
    }
}

/// What the parser found in the byte stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ParseEvent {
    /// A packet with a valid CRC.
    Packet(Packet),
    /// A complete frame whose CRC did not match. The id is what the frame
    /// claimed (a servo with that id answers with a CRC error status).
    CrcError { id: u8, instruction: u8 },
}

/// Streaming Protocol 2.0 parser: feed it bytes as they arrive and pull
/// events. Garbage before a header is skipped; a bad CRC or an absurd length
/// drops only the first header byte, so a real packet hidden behind a fake
/// header is still found.
#[derive(Debug, Default)]
pub struct Parser {
    buf: Vec<u8>,
}

impl Parser {
    pub fn new() -> Self {
        Self::default()
    }

    /// Append received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes held waiting for the rest of a packet.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// The inter-packet timeout: the frame at the front will never complete,
    /// so give up on its header and rescan what follows it.
    pub fn timeout(&mut self) {
        if let Some(pos) = find_header(&self.buf) {
            self.buf.drain(..pos + 1);
        } else {
            self.buf.clear();
        }
    }

    /// The next complete event, if any.
    pub fn next_event(&mut self) -> Option<ParseEvent> {
        loop {
            let Some(pos) = find_header(&self.buf) else {
                // Keep a possible partial header at the end.
                let keep = partial_header_suffix(&self.buf);
                let drop = self.buf.len() - keep;
                self.buf.drain(..drop);
                return None;
            };
            self.buf.drain(..pos);
            if self.buf.len() < 7 {
                return None;
            }
            let id = self.buf[4];
            let len = u16::from_le_bytes([self.buf[5], self.buf[6]]) as usize;
            if !(3..=MAX_LEN_FIELD).contains(&len) {
                self.buf.drain(..1);
                continue;
            }
            let total = 7 + len;
            if self.buf.len() < total {
                return None;
            }
            let crc_rx = u16::from_le_bytes([self.buf[total - 2], self.buf[total - 1]]);
            let crc = crc16(&self.buf[..total - 2]);
            let instruction = self.buf[7];
            if crc != crc_rx {
                self.buf.drain(..1);
                return Some(ParseEvent::CrcError { id, instruction });
            }
            let params = unstuff(&self.buf[8..total - 2]);
            self.buf.drain(..total);
            return Some(ParseEvent::Packet(Packet {
                id,
                instruction,
                params,
            }));
        }
    }
}

fn find_header(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == HEADER)
}

/// Length of the longest suffix of `buf` that is a proper prefix of the header.
fn partial_header_suffix(buf: &[u8]) -> usize {
    (1..=3.min(buf.len()))
        .rev()
        .find(|&k| buf[buf.len() - k..] == HEADER[..k])
        .unwrap_or(0)
}

/// Parse every packet in a complete byte string (tests and clients): events
/// in order, running the timeout rule at the end until nothing is left.
pub fn parse_all(bytes: &[u8]) -> Vec<ParseEvent> {
    let mut p = Parser::new();
    p.push(bytes);
    let mut out = Vec::new();
    loop {
        while let Some(ev) = p.next_event() {
            out.push(ev);
        }
        if p.pending() == 0 || find_header(&p.buf).is_none() {
            return out;
        }
        p.timeout();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_table_matches_emanual() {
        // First and last entries of the table printed in the e-Manual.
        assert_eq!(&CRC_TABLE[..4], &[0x0000, 0x8005, 0x800F, 0x000A]);
        assert_eq!(CRC_TABLE[255], 0x0202);
        assert_eq!(CRC_TABLE[8], 0x8033);
    }

    #[test]
    fn emanual_read_vector() {
        let pkt = encode_instruction(1, inst::READ, &[0x84, 0x00, 0x04, 0x00]);
        assert_eq!(
            pkt,
            [
                0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02, 0x84, 0x00, 0x04, 0x00, 0x1D, 0x15
            ]
        );
    }

    #[test]
    fn emanual_ping_and_status_vectors() {
        assert_eq!(
            encode_instruction(1, inst::PING, &[]),
            [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E]
        );
        // Status for model 1030 (0x0406), firmware 38 (0x26).
        assert_eq!(
            encode_status(1, 0, &[0x06, 0x04, 0x26]),
            [
                0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26, 0x65, 0x5D
            ]
        );
    }

    #[test]
    fn emanual_write_vector() {
        // Write 512 to Goal Position (116) of id 1 (e-Manual example).
        assert_eq!(
            encode_instruction(1, inst::WRITE, &[0x74, 0x00, 0x00, 0x02, 0x00, 0x00]),
            [
                0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x09, 0x00, 0x03, 0x74, 0x00, 0x00, 0x02, 0x00, 0x00,
                0xCA, 0x89
            ]
        );
    }

    #[test]
    fn stuffing_round_trip() {
        let body = [0x03, 0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD, 0xFD];
        let s = stuff(&body);
        assert_eq!(
            s,
            [
                0x03, 0xFF, 0xFF, 0xFD, 0xFD, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0xFD
            ]
        );
        assert_eq!(unstuff(&s), body);
        let pkt = encode(7, inst::WRITE, &body[1..]);
        assert!(!pkt[4..].windows(4).any(|w| w == HEADER));
        match &parse_all(&pkt)[..] {
            [ParseEvent::Packet(p)] => {
                assert_eq!(p.id, 7);
                assert_eq!(p.params, body[1..]);
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn bad_crc_reported_with_id() {
        let mut pkt = encode_instruction(12, inst::PING, &[]);
        let n = pkt.len();
        pkt[n - 1] ^= 0x01;
        assert_eq!(
            parse_all(&pkt),
            vec![ParseEvent::CrcError {
                id: 12,
                instruction: inst::PING
            }]
        );
    }

    #[test]
    fn split_delivery() {
        let pkt = encode_instruction(3, inst::READ, &[0x84, 0, 4, 0]);
        let mut p = Parser::new();
        for b in &pkt[..pkt.len() - 1] {
            p.push(&[*b]);
            assert!(p.next_event().is_none());
        }
        p.push(&pkt[pkt.len() - 1..]);
        assert!(matches!(p.next_event(), Some(ParseEvent::Packet(_))));
        assert_eq!(p.pending(), 0);
    }
}
