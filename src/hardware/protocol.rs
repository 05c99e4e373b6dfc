//! The serial LED protocol (docs/hardware.md), shared by host and firmware.
//!
//! Host -> device frame:
//!
//! | bytes | meaning |
//! |---|---|
//! | `A5 5A` | magic |
//! | u8 | protocol version, 1 |
//! | u8 | sequence number |
//! | u16 LE | LED count K |
//! | K x u16 LE | duty values, 0 = off, 65535 = full |
//! | u16 LE | CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over version .. last duty |
//!
//! Device -> host reply: `06 seq` (ACK, applied) or `15 seq` (NAK, rejected: bad CRC or
//! wrong count). A frame is applied whole or not at all.

use crc::{CRC_16_IBM_3740, Crc};

/// Start of every frame.
pub const MAGIC: [u8; 2] = [0xA5, 0x5A];
/// The protocol version this host speaks.
pub const VERSION: u8 = 1;
/// Reply byte: frame applied.
pub const ACK: u8 = 0x06;
/// Reply byte: frame rejected.
pub const NAK: u8 = 0x15;
/// Bytes of a frame besides the duty values: magic, version, sequence, count, CRC.
pub const OVERHEAD: usize = 2 + 1 + 1 + 2 + 2;

/// CRC-16/CCITT-FALSE (the catalogue calls it CRC-16/IBM-3740).
pub const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// Drive value in [0, 1] to a 16-bit duty (rounded, clamped).
pub fn duty(value: f64) -> u16 {
    (value.clamp(0.0, 1.0) * 65535.0).round() as u16
}

/// The most LEDs one frame can carry (its count is a u16).
pub const MAX_LEDS: usize = u16::MAX as usize;

/// A frame that cannot be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("a frame carries at most {MAX_LEDS} LEDs, got {leds}")]
pub struct TooManyLeds {
    /// The number of duty values given.
    pub leds: usize,
}

/// Encodes one frame.
pub fn encode_frame(sequence: u8, duties: &[u16]) -> Result<Vec<u8>, TooManyLeds> {
    let count = u16::try_from(duties.len()).map_err(|_| TooManyLeds { leds: duties.len() })?;
    let mut frame = Vec::with_capacity(OVERHEAD + 2 * duties.len());
    frame.extend_from_slice(&MAGIC);
    frame.push(VERSION);
    frame.push(sequence);
    frame.extend_from_slice(&count.to_le_bytes());
    for d in duties {
        frame.extend_from_slice(&d.to_le_bytes());
    }
    let crc = CRC16.checksum(&frame[2..]);
    frame.extend_from_slice(&crc.to_le_bytes());
    Ok(frame)
}

/// A reply from the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reply {
    /// The frame with this sequence number was applied.
    Ack(u8),
    /// The frame with this sequence number was rejected.
    Nak(u8),
}

/// How every frame starts: its magic and the protocol version. A device only ever answers
/// with ACK or NAK and a sequence number, so these bytes coming back are an echo.
pub const FRAME_START: [u8; 3] = [MAGIC[0], MAGIC[1], VERSION];

/// Whether `bytes` hold the start of a frame ([`FRAME_START`]).
pub fn holds_frame_start(bytes: &[u8]) -> bool {
    bytes.windows(FRAME_START.len()).any(|w| w == FRAME_START)
}

/// Finds the first complete reply in `bytes`; returns it and the bytes consumed. Bytes that
/// are neither ACK nor NAK are skipped (line noise).
pub fn parse_reply(bytes: &[u8]) -> (Option<Reply>, usize) {
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            ACK | NAK if i + 1 < bytes.len() => {
                let reply = if bytes[i] == ACK {
                    Reply::Ack(bytes[i + 1])
                } else {
                    Reply::Nak(bytes[i + 1])
                };
                return (Some(reply), i + 2);
            }
            ACK | NAK => return (None, i),
            _ => i += 1,
        }
    }
    (None, i)
}

/// Writes frames as hex, one line per frame (`--dry-run`).
pub fn hex(frame: &[u8]) -> String {
    frame
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_is_ccitt_false() {
        // The catalogue's check value for "123456789".
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
    }

    #[test]
    fn frame_matches_a_hand_computed_one() {
        // Two LEDs: full and 0x1234, sequence 7. CRC-16/CCITT-FALSE of
        // 01 07 02 00 FF FF 34 12, computed bit by bit below, independently of the crate.
        let frame = encode_frame(7, &[0xFFFF, 0x1234]).unwrap();
        let body = [0x01u8, 0x07, 0x02, 0x00, 0xFF, 0xFF, 0x34, 0x12];
        let mut crc: u16 = 0xFFFF;
        for byte in body {
            crc ^= u16::from(byte) << 8;
            for _ in 0..8 {
                crc = if crc & 0x8000 != 0 {
                    (crc << 1) ^ 0x1021
                } else {
                    crc << 1
                };
            }
        }
        let mut expected = vec![0xA5, 0x5A];
        expected.extend_from_slice(&body);
        expected.extend_from_slice(&crc.to_le_bytes());
        assert_eq!(frame, expected);
        assert_eq!(hex(&frame[..4]), "A5 5A 01 07");
    }

    #[test]
    fn duties_round_and_clamp() {
        assert_eq!(duty(0.0), 0);
        assert_eq!(duty(1.0), 65535);
        assert_eq!(duty(2.0), 65535);
        assert_eq!(duty(-1.0), 0);
        assert_eq!(duty(0.5), 32768);
    }

    #[test]
    fn replies_skip_noise_and_wait_for_complete_pairs() {
        assert_eq!(parse_reply(&[0x00, 0x06, 0x09]), (Some(Reply::Ack(9)), 3));
        assert_eq!(parse_reply(&[0x15, 0x02]), (Some(Reply::Nak(2)), 2));
        assert_eq!(parse_reply(&[0x15]), (None, 0));
        assert_eq!(parse_reply(&[0x41, 0x42]), (None, 2));
    }
}
