//! Not on the 1 kHz path (tests, tools, logs). candump log format (`candump -L`): `(1700000000.123456) can0
//! 123#DEADBEEF`, one event per line. The writer formats into a caller's buffer (no allocation; fine off the
//! RT thread on a drained queue); the reader parses a whole log for replay tests, with typed errors that
//! carry line numbers. Error frames are written as can-utils does, with the `CAN_ERR_FLAG` id in 8 hex
//! digits; canplayer and log2asc read both.

use core::fmt::Write as _;

use super::error_frame::{self, CAN_ERR_CLASS_MASK, CAN_ERR_FLAG};
use super::{BusEvent, CanFrame};

/// Longest line the writer produces: `(` 20 digits `.` 6 `) ` iface (≤ 15) ` ` 8 `#` 16 `\n`.
pub const MAX_LINE: usize = 80;

/// Why a line could not be written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WriteError {
    #[error("candump line does not fit in a {0}-byte buffer")]
    BufferTooSmall(usize),
    #[error("interface name must be 1..=15 characters without spaces")]
    BadInterface,
}

struct SliceWriter<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl core::fmt::Write for SliceWriter<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let end = self.pos + s.len();
        if end > self.buf.len() {
            return Err(core::fmt::Error);
        }
        self.buf[self.pos..end].copy_from_slice(s.as_bytes());
        self.pos = end;
        Ok(())
    }
}

/// Writes one line (with its newline) for `event` received at `timestamp_ns` (ns since the Unix epoch) on
/// `iface`; returns the number of bytes written.
pub fn write_line(
    buf: &mut [u8],
    timestamp_ns: u64,
    iface: &str,
    event: &BusEvent,
) -> Result<usize, WriteError> {
    if iface.is_empty() || iface.len() > 15 || iface.contains(char::is_whitespace) {
        return Err(WriteError::BadInterface);
    }
    let cap = buf.len();
    let mut w = SliceWriter { buf, pos: 0 };
    let secs = timestamp_ns / 1_000_000_000;
    let micros = (timestamp_ns % 1_000_000_000) / 1000;
    let body = |w: &mut SliceWriter<'_>| -> core::fmt::Result {
        write!(w, "({secs}.{micros:06}) {iface} ")?;
        let (id_text_ext, id, data): (bool, u32, &[u8]);
        let err_data;
        match event {
            BusEvent::Frame(f) => {
                id_text_ext = f.is_extended();
                id = f.id();
                data = f.data();
            }
            BusEvent::Error(kind) => {
                let (class, d) = error_frame::encode(*kind);
                err_data = d;
                id_text_ext = true;
                id = CAN_ERR_FLAG | class;
                data = &err_data;
            }
        }
        if id_text_ext {
            write!(w, "{id:08X}#")?;
        } else {
            write!(w, "{id:03X}#")?;
        }
        for b in data {
            write!(w, "{b:02X}")?;
        }
        w.write_str("\n")
    };
    body(&mut w).map_err(|_| WriteError::BufferTooSmall(cap))?;
    Ok(w.pos)
}

/// One parsed line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogRecord<'a> {
    pub timestamp_ns: u64,
    pub iface: &'a str,
    pub event: BusEvent,
}

/// What is wrong with a line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    #[error("expected `(seconds.fraction)` timestamp")]
    BadTimestamp,
    #[error("missing interface name")]
    MissingInterface,
    #[error("expected `ID#DATA`")]
    MissingFrame,
    #[error("CAN id must be 3 (standard) or 8 (extended) hex digits")]
    BadId,
    #[error("data must be pairs of hex digits")]
    BadData,
    #[error("more than 8 data bytes")]
    TooLong,
    #[error("{0} frames are not supported")]
    Unsupported(&'static str),
    #[error("unexpected text after the frame")]
    Trailing,
}

/// A line error with its 1-based line number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("candump line {line}: {error}")]
pub struct ReadError {
    pub line: usize,
    pub error: LineError,
}

fn parse_timestamp(t: &str) -> Result<u64, LineError> {
    let inner = t
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or(LineError::BadTimestamp)?;
    let (secs, frac) = inner.split_once('.').ok_or(LineError::BadTimestamp)?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if !digits(secs) || !digits(frac) || frac.len() > 9 {
        return Err(LineError::BadTimestamp);
    }
    let secs: u64 = secs.parse().map_err(|_| LineError::BadTimestamp)?;
    let frac_val: u64 = frac.parse().map_err(|_| LineError::BadTimestamp)?;
    let frac_ns = frac_val * 10u64.pow(9 - frac.len() as u32);
    secs.checked_mul(1_000_000_000)
        .and_then(|s| s.checked_add(frac_ns))
        .ok_or(LineError::BadTimestamp)
}

/// Two hex digits. Checked by hand: `from_str_radix` would also take a sign (`+F`).
fn hex_byte(p: &[u8]) -> Option<u8> {
    let digit = |b: u8| char::from(b).to_digit(16);
    match p {
        [hi, lo] => Some((digit(*hi)? << 4 | digit(*lo)?) as u8),
        _ => None,
    }
}

fn parse_frame(text: &str) -> Result<BusEvent, LineError> {
    if text.contains("##") {
        return Err(LineError::Unsupported("CAN FD"));
    }
    let (id_text, data_text) = text.split_once('#').ok_or(LineError::MissingFrame)?;
    if !id_text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(LineError::BadId);
    }
    let extended = match id_text.len() {
        3 => false,
        8 => true,
        _ => return Err(LineError::BadId),
    };
    let id = u32::from_str_radix(id_text, 16).map_err(|_| LineError::BadId)?;
    if data_text.starts_with(['R', 'r']) {
        return Err(LineError::Unsupported("remote"));
    }
    let raw = data_text.as_bytes();
    if raw.len() % 2 != 0 {
        return Err(LineError::BadData);
    }
    if raw.len() > 16 {
        return Err(LineError::TooLong);
    }
    let mut data = [0u8; 8];
    for (i, pair) in raw.chunks(2).enumerate() {
        data[i] = hex_byte(pair).ok_or(LineError::BadData)?;
    }
    let data = &data[..raw.len() / 2];
    if extended && id & CAN_ERR_FLAG != 0 {
        return Ok(BusEvent::Error(error_frame::classify(
            id & CAN_ERR_CLASS_MASK,
            data,
        )));
    }
    let frame = if extended {
        CanFrame::new_extended(id, data)
    } else {
        CanFrame::new(id, data)
    };
    frame.map(BusEvent::Frame).map_err(|_| LineError::BadId)
}

/// Parses one line (without its newline).
pub fn parse_line(line: &str) -> Result<LogRecord<'_>, LineError> {
    let mut parts = line.split_whitespace();
    let timestamp_ns = parse_timestamp(parts.next().ok_or(LineError::BadTimestamp)?)?;
    let iface = parts.next().ok_or(LineError::MissingInterface)?;
    let event = parse_frame(parts.next().ok_or(LineError::MissingFrame)?)?;
    // candump -L may append ` T` / ` R` (direction) on newer can-utils; anything else is an error.
    match parts.next() {
        None | Some("T" | "R") => {}
        Some(_) => return Err(LineError::Trailing),
    }
    if parts.next().is_some() {
        return Err(LineError::Trailing);
    }
    Ok(LogRecord {
        timestamp_ns,
        iface,
        event,
    })
}

/// Every non-blank line of a log, in order.
pub fn read_log(text: &str) -> impl Iterator<Item = Result<LogRecord<'_>, ReadError>> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| parse_line(l.trim()).map_err(|error| ReadError { line: i + 1, error }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::can::CanErrorKind;

    #[test]
    fn writes_the_candump_format() {
        let mut buf = [0u8; MAX_LINE];
        let f = CanFrame::new(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        let n = write_line(
            &mut buf,
            1_700_000_000_123_456_789,
            "can0",
            &BusEvent::Frame(f),
        )
        .unwrap();
        assert_eq!(&buf[..n], b"(1700000000.123456) can0 123#DEADBEEF\n");
        let n = write_line(
            &mut buf,
            5_000,
            "vcan0",
            &BusEvent::Frame(CanFrame::new(0x80, &[]).unwrap()),
        )
        .unwrap();
        assert_eq!(&buf[..n], b"(0.000005) vcan0 080#\n");
        let n = write_line(&mut buf, 0, "can0", &BusEvent::Error(CanErrorKind::BusOff)).unwrap();
        assert_eq!(&buf[..n], b"(0.000000) can0 20000040#0000000000000000\n");
        assert_eq!(
            write_line(&mut buf[..10], 0, "can0", &BusEvent::Frame(f)),
            Err(WriteError::BufferTooSmall(10))
        );
        assert_eq!(
            write_line(&mut buf, 0, "can 0", &BusEvent::Frame(f)),
            Err(WriteError::BadInterface)
        );
    }

    #[test]
    fn reads_with_line_numbers() {
        let log = "(1.5) can0 181#0102\n\n(2.000001) can0 1ABCDEF0#\n(3.0) can0 12#00\n";
        let recs: Vec<_> = read_log(log).collect();
        let r0 = recs[0].as_ref().unwrap();
        assert_eq!(r0.timestamp_ns, 1_500_000_000);
        assert_eq!(
            r0.event,
            BusEvent::Frame(CanFrame::new(0x181, &[1, 2]).unwrap())
        );
        let r1 = recs[1].as_ref().unwrap();
        assert_eq!(
            r1.event,
            BusEvent::Frame(CanFrame::new_extended(0x1ABC_DEF0, &[]).unwrap())
        );
        assert_eq!(
            recs[2],
            Err(ReadError {
                line: 4,
                error: LineError::BadId
            })
        );
        for (line, e) in [
            ("1.0 can0 123#00", LineError::BadTimestamp),
            ("(1.0) can0", LineError::MissingFrame),
            ("(1.0) can0 123#0", LineError::BadData),
            ("(1.0) can0 123#0G", LineError::BadData),
            ("(1.0) can0 123#+F", LineError::BadData),
            ("(1.0) can0 123#R", LineError::Unsupported("remote")),
            ("(1.0) can0 123##1AA", LineError::Unsupported("CAN FD")),
            ("(1.0) can0 123#000000000000000000", LineError::TooLong),
            ("(1.0) can0 123#00 junk", LineError::Trailing),
            ("(1.0) can0 800#00", LineError::BadId),
        ] {
            assert_eq!(parse_line(line).map(|_| ()), Err(e), "{line}");
        }
    }
}
