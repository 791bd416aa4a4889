//! `candump -L` logs: `(<seconds>.<micros>) <iface> <ID>#<DATA>`, the log format everywhere in
//! rinsw (DESIGN.md). Read and written here with our own parser rather than socketcan's
//! `dump::Reader`: that one allocates per line, reports errors without a line number, stops on
//! a blank line and yields socketcan frame types, while the codecs want [`CanFrame`] values and
//! users want `file:line` in messages. The grammar is the same (a test checks both parsers agree
//! on a real log): 3 hex digits = standard ID, 8 = extended (never decided by the value), an
//! 8-digit ID with `CAN_ERR_FLAG` (0x20000000) is an error frame, `#R` a remote frame, an
//! optional `_<dlc>` suffix and an optional direction field (`candump -x`). A CAN FD frame is
//! `<ID>##<flags><DATA>`: one hex digit of flags (BRS = 1, ESI = 2), then 0–64 bytes whose count
//! is a CAN FD length (0–8, 12, 16, 20, 24, 32, 48, 64).
//!
//! Policy for bad lines ([`Policy`]): a malformed line is an error naming `file:line` under
//! [`Policy::Strict`]; under [`Policy::Skip`] it is counted, the first one is kept for the
//! report, and reading goes on (a truncated last line of a live capture should not stop the
//! replay of the hours before it). Lines that are well formed but carry no data frame (remote
//! and error frames) are counted and skipped under both policies; blank lines are ignored.

use super::{CanFrame, FdFlags, EXTENDED_ID_MASK, MAX_PAYLOAD, STANDARD_ID_MAX};
use serde::Serialize;
use std::fmt;
use std::io::{self, BufRead, Write};
use std::path::Path;

/// A network interface name (`can0`), stored inline: at most 15 bytes like Linux's IFNAMSIZ.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Iface {
    buf: [u8; 15],
    len: u8,
}

impl Iface {
    /// `None` for an empty or too long name, or one with whitespace or non-ASCII.
    pub fn new(name: &str) -> Option<Self> {
        let b = name.as_bytes();
        if b.is_empty() || b.len() > 15 || !b.iter().all(|c| c.is_ascii_graphic()) {
            return None;
        }
        let mut buf = [0u8; 15];
        buf[..b.len()].copy_from_slice(b);
        Some(Self {
            buf,
            len: b.len() as u8,
        })
    }

    pub fn as_str(&self) -> &str {
        // Only ASCII is ever stored.
        std::str::from_utf8(&self.buf[..self.len as usize]).unwrap_or("?")
    }
}

impl fmt::Debug for Iface {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl fmt::Display for Iface {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Replay speed of a log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// The log's own timing.
    Original,
    /// As fast as the consumer goes.
    Fast,
}

crate::named!(Pace, "pace", [Original => "original", Fast => "fast"]);

/// One logged data frame (classical or CAN FD).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogRecord {
    /// Time stamp in microseconds, exactly as written.
    pub t_us: u64,
    pub iface: Iface,
    pub frame: CanFrame,
}

impl LogRecord {
    /// Time stamp in seconds.
    pub fn t(&self) -> f64 {
        self.t_us as f64 * 1e-6
    }
}

impl fmt::Display for LogRecord {
    /// The `candump -L` line (upper-case hex, 3 or 8 ID digits, no newline).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "({}.{:06}) {} ",
            self.t_us / 1_000_000,
            self.t_us % 1_000_000,
            self.iface
        )?;
        if self.frame.extended {
            write!(f, "{:08X}#", self.frame.id)?;
        } else {
            write!(f, "{:03X}#", self.frame.id)?;
        }
        if let Some(flags) = self.frame.fd {
            write!(f, "#{:X}", flags.nibble())?;
        }
        for b in self.frame.payload() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// What a well-formed line held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Line {
    Frame(LogRecord),
    /// A remote frame (`#R`): no data, skipped.
    Remote,
    /// An error frame (`CAN_ERR_FLAG` in the ID): bus state, not data, skipped.
    ErrorFrame,
    Blank,
}

/// Why a line is malformed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    #[error("bad timestamp, expected (<seconds>.<fraction>)")]
    Timestamp,
    #[error("bad interface name")]
    Iface,
    #[error("missing '#' between ID and data")]
    NoSeparator,
    #[error("bad ID, expected 3 hex digits (standard, ≤ 7FF) or 8 (extended, ≤ 1FFFFFFF)")]
    Id,
    #[error("bad data, expected 0 to 8 bytes as hex pairs")]
    Data,
    #[error("bad CAN FD data, expected a flags digit then 0-8, 12, 16, 20, 24, 32, 48 or 64 bytes as hex pairs")]
    FdData,
    #[error("unexpected text after the frame (only a direction R or T may follow)")]
    Trailing,
    #[error("missing fields, expected (<seconds>) <iface> <ID>#<DATA>")]
    Short,
}

/// Parse one `candump -L` line (without its newline).
pub fn parse_line(line: &str) -> Result<Line, LineError> {
    let line = line.trim();
    if line.is_empty() {
        return Ok(Line::Blank);
    }
    let mut fields = line.split_ascii_whitespace();
    let ts = fields.next().ok_or(LineError::Short)?;
    let t_us = parse_timestamp(ts).ok_or(LineError::Timestamp)?;
    let iface = Iface::new(fields.next().ok_or(LineError::Short)?).ok_or(LineError::Iface)?;
    let frame = fields.next().ok_or(LineError::Short)?;
    match fields.next() {
        None | Some("R" | "T" | "r" | "t") => {}
        Some(_) => return Err(LineError::Trailing),
    }
    if fields.next().is_some() {
        return Err(LineError::Trailing);
    }
    let (id_s, data) = frame.split_once('#').ok_or(LineError::NoSeparator)?;
    if !id_s.bytes().all(|c| c.is_ascii_hexdigit()) {
        return Err(LineError::Id);
    }
    let raw = u32::from_str_radix(id_s, 16).map_err(|_| LineError::Id)?;
    let (id, extended) = match id_s.len() {
        3 if raw <= STANDARD_ID_MAX => (raw, false),
        8 if raw & 0x2000_0000 != 0 && raw & !0x3FFF_FFFF == 0 => return Ok(Line::ErrorFrame),
        8 if raw <= EXTENDED_ID_MASK => (raw, true),
        _ => return Err(LineError::Id),
    };
    if let Some(fd) = data.strip_prefix('#') {
        let flags = fd.bytes().next().and_then(hex).ok_or(LineError::FdData)?;
        let hexdata = &fd[1..];
        let mut bytes = [0u8; MAX_PAYLOAD];
        let n = hex_pairs(hexdata, &mut bytes).ok_or(LineError::FdData)?;
        let frame = CanFrame::new_fd(id, extended, &bytes[..n], FdFlags::from_nibble(flags))
            .ok_or(LineError::FdData)?;
        return Ok(Line::Frame(LogRecord { t_us, iface, frame }));
    }
    if let Some(r) = data.strip_prefix('R') {
        let ok = r.is_empty() || (r.len() == 1 && r.bytes().all(|c| c.is_ascii_digit()));
        return if ok {
            Ok(Line::Remote)
        } else {
            Err(LineError::Data)
        };
    }
    // `_<dlc>`: the raw DLC 9–15 of an 8-byte classical frame; the payload is still 8 bytes.
    let data = match data.split_once('_') {
        Some((d, dlc))
            if d.len() == 16 && dlc.len() == 1 && dlc.bytes().all(|c| c.is_ascii_hexdigit()) =>
        {
            d
        }
        Some(_) => return Err(LineError::Data),
        None => data,
    };
    let mut bytes = [0u8; 8];
    let n = hex_pairs(data, &mut bytes).ok_or(LineError::Data)?;
    let frame = CanFrame::new(id, extended, &bytes[..n]).ok_or(LineError::Data)?;
    Ok(Line::Frame(LogRecord { t_us, iface, frame }))
}

/// Hex pairs into `out`; the number of bytes, `None` for an odd count, a non-hex digit or more
/// bytes than `out` holds.
fn hex_pairs(text: &str, out: &mut [u8]) -> Option<usize> {
    let t = text.as_bytes();
    if !t.len().is_multiple_of(2) || t.len() / 2 > out.len() {
        return None;
    }
    for (o, pair) in out.iter_mut().zip(t.chunks_exact(2)) {
        *o = hex(pair[0])? << 4 | hex(pair[1])?;
    }
    Some(t.len() / 2)
}

fn hex(c: u8) -> Option<u8> {
    (c as char).to_digit(16).map(|d| d as u8)
}

/// `(1469439874.299591)` → µs. Any fraction length up to 9 digits (candump writes 6).
fn parse_timestamp(s: &str) -> Option<u64> {
    let inner = s.strip_prefix('(')?.strip_suffix(')')?;
    let (sec, frac) = inner.split_once('.')?;
    if sec.is_empty()
        || frac.is_empty()
        || frac.len() > 9
        || !sec.bytes().all(|c| c.is_ascii_digit())
        || !frac.bytes().all(|c| c.is_ascii_digit())
    {
        return None;
    }
    let sec: u64 = sec.parse().ok()?;
    let mut us: u64 = 0;
    for k in 0..6 {
        let d = frac
            .as_bytes()
            .get(k)
            .map(|c| (c - b'0') as u64)
            .unwrap_or(0);
        us = us * 10 + d;
    }
    sec.checked_mul(1_000_000)?.checked_add(us)
}

/// What to do with a malformed line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Policy {
    /// Stop with an error naming `file:line`.
    Strict,
    /// Count it and go on; the first one is kept in [`LogReader::first_error`].
    #[default]
    Skip,
}

/// Lines read but not returned as frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SkipCounts {
    pub malformed: u64,
    pub remote: u64,
    pub error_frames: u64,
}

impl SkipCounts {
    pub fn total(&self) -> u64 {
        self.malformed + self.remote + self.error_frames
    }
}

/// Reading failures, with where.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{path}: {source}")]
    Io { path: String, source: io::Error },
    #[error("{path}:{line}: {reason}: `{text}`")]
    Malformed {
        path: String,
        line: u64,
        reason: LineError,
        text: String,
    },
}

/// Streams the frames of a log; one line buffer, no allocation per line.
pub struct LogReader<R> {
    path: String,
    rdr: R,
    buf: String,
    line: u64,
    policy: Policy,
    /// What was skipped so far.
    pub skipped: SkipCounts,
    /// The first malformed line under [`Policy::Skip`].
    pub first_error: Option<LogError>,
}

impl LogReader<io::BufReader<std::fs::File>> {
    pub fn open(path: &Path, policy: Policy) -> Result<Self, LogError> {
        let f = std::fs::File::open(path).map_err(|source| LogError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Ok(Self::new(
            io::BufReader::new(f),
            &path.display().to_string(),
            policy,
        ))
    }
}

impl<R: BufRead> LogReader<R> {
    /// `path` names the source in messages.
    pub fn new(rdr: R, path: &str, policy: Policy) -> Self {
        Self {
            path: path.to_string(),
            rdr,
            buf: String::with_capacity(128),
            line: 0,
            policy,
            skipped: SkipCounts::default(),
            first_error: None,
        }
    }

    /// The next data frame, `Ok(None)` at the end.
    pub fn next_record(&mut self) -> Result<Option<LogRecord>, LogError> {
        loop {
            self.buf.clear();
            let n = self
                .rdr
                .read_line(&mut self.buf)
                .map_err(|source| LogError::Io {
                    path: self.path.clone(),
                    source,
                })?;
            if n == 0 {
                return Ok(None);
            }
            self.line += 1;
            match parse_line(&self.buf) {
                Ok(Line::Frame(r)) => return Ok(Some(r)),
                Ok(Line::Blank) => {}
                Ok(Line::Remote) => self.skipped.remote += 1,
                Ok(Line::ErrorFrame) => self.skipped.error_frames += 1,
                Err(reason) => {
                    let err = LogError::Malformed {
                        path: self.path.clone(),
                        line: self.line,
                        reason,
                        text: self.buf.trim().chars().take(80).collect(),
                    };
                    if self.policy == Policy::Strict {
                        return Err(err);
                    }
                    self.skipped.malformed += 1;
                    if self.first_error.is_none() {
                        self.first_error = Some(err);
                    }
                }
            }
        }
    }
}

impl<R: BufRead> Iterator for LogReader<R> {
    type Item = Result<LogRecord, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().transpose()
    }
}

/// A whole log in memory, and what was skipped.
pub fn read_all(
    path: &Path,
    policy: Policy,
) -> Result<(Vec<LogRecord>, LogReader<io::BufReader<std::fs::File>>), LogError> {
    let mut r = LogReader::open(path, policy)?;
    let mut out = Vec::new();
    while let Some(rec) = r.next_record()? {
        out.push(rec);
    }
    Ok((out, r))
}

/// Write one record as a `candump -L` line.
pub fn write_record<W: Write>(w: &mut W, r: &LogRecord) -> io::Result<()> {
    writeln!(w, "{r}")
}

/// Write records as a `candump -L` log.
pub fn write_all(path: &Path, records: &[LogRecord]) -> io::Result<()> {
    let mut w = io::BufWriter::new(std::fs::File::create(path)?);
    for r in records {
        write_record(&mut w, r)?;
    }
    w.flush()
}

/// Merge two logs by time; at equal time stamps `a` comes first, each keeps its own order.
pub fn merge(a: &[LogRecord], b: &[LogRecord]) -> Vec<LogRecord> {
    let mut out = Vec::with_capacity(a.len() + b.len());
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        if b[j].t_us < a[i].t_us {
            out.push(b[j]);
            j += 1;
        } else {
            out.push(a[i]);
            i += 1;
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[j..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(line: &str) -> LogRecord {
        match parse_line(line) {
            Ok(Line::Frame(r)) => r,
            other => panic!("{line}: {other:?}"),
        }
    }

    #[test]
    fn parses_and_writes_back_identical_text() {
        for line in [
            "(1469439874.299591) can1 080#",
            "(0.004896) can0 260#08FFFB0000001884",
            "(12.000100) vcan0 1FFFFFFF#0102",
            "(12.000100) vcan0 00000123#01",
        ] {
            assert_eq!(frame(line).to_string(), line);
        }
        let r = frame("(0.004896) can0 260#08FFFB0000001884");
        assert_eq!(r.t_us, 4896);
        assert_eq!(r.iface.as_str(), "can0");
        assert_eq!(
            (r.frame.id, r.frame.extended, r.frame.len),
            (0x260, false, 8)
        );
        // Eight digits mean extended whatever the value; three mean standard.
        let r = frame("(1.000000) can0 00000123#01");
        assert!(r.frame.extended && r.frame.id == 0x123);
        // Lower-case hex, direction field, len8 DLC suffix.
        let r = frame("(1.5) can0 1ab#deadbeef T");
        assert_eq!(
            (r.frame.id, r.frame.payload()),
            (0x1AB, &[0xDE, 0xAD, 0xBE, 0xEF][..])
        );
        assert_eq!(r.t_us, 1_500_000);
        let r = frame("(1.000000) can0 123#1122334455667788_E");
        assert_eq!(r.frame.len, 8);
    }

    #[test]
    fn can_fd_lines_read_and_write_back() {
        let mut long = String::from("(2.000000) can1 18FEF100##1");
        for i in 0..64 {
            long.push_str(&format!("{i:02X}"));
        }
        for line in [
            "(1.000000) can0 123##0",
            "(1.000000) can0 123##100112233445566778899AABB",
            "(1.000000) can0 7FF##3DEAD",
            long.as_str(),
        ] {
            assert_eq!(frame(line).to_string(), line);
        }
        let r = frame("(1.000000) can0 123##100112233445566778899AABB");
        assert_eq!((r.frame.len, r.frame.extended), (12, false));
        assert_eq!(
            r.frame.fd,
            Some(FdFlags {
                brs: true,
                esi: false
            })
        );
        assert_eq!(r.frame.payload()[11], 0xBB);
        let r = frame(&long);
        assert_eq!(
            (r.frame.len, r.frame.id, r.frame.extended),
            (64, 0x18FE_F100, true)
        );
        // Lower-case hex and the kernel's FDF bit (4) in the flags nibble, as newer candumps write.
        let r = frame("(1.0) can0 123##5aabb");
        assert_eq!(
            r.frame.fd,
            Some(FdFlags {
                brs: true,
                esi: false
            })
        );
        assert_eq!(r.frame.payload(), &[0xAA, 0xBB]);
        // A classical frame of 8 bytes and a CAN FD frame of 8 bytes are different frames.
        assert_ne!(
            frame("(1.0) can0 123#0011223344556677").frame,
            frame("(1.0) can0 123##00011223344556677").frame
        );
    }

    #[test]
    fn non_classical_frames_are_recognised_not_errors() {
        assert_eq!(parse_line("(1.000000) can0 104#R"), Ok(Line::Remote));
        assert_eq!(parse_line("(1.000000) can0 110#R4"), Ok(Line::Remote));
        assert_eq!(
            parse_line("(1.000000) can1 20000004#000C000000000000"),
            Ok(Line::ErrorFrame)
        );
        assert_eq!(parse_line("   "), Ok(Line::Blank));
    }

    #[test]
    fn malformed_lines_each_class() {
        use LineError::*;
        for (line, want) in [
            ("1.0 can0 123#00", Timestamp),
            ("(1) can0 123#00", Timestamp),
            ("(x.5) can0 123#00", Timestamp),
            ("(1.0)", Short),
            ("(1.0) can0", Short),
            ("(1.0) can0 12300", NoSeparator),
            ("(1.0) can0 800#00", Id),
            ("(1.0) can0 12#00", Id),
            ("(1.0) can0 7FFFFFFF#00", Id),
            ("(1.0) can0 +12#00", Id),
            ("(1.0) can0 123#0", Data),
            ("(1.0) can0 123#0G", Data),
            ("(1.0) can0 123#001122334455667788", Data),
            ("(1.0) can0 123##", FdData),
            ("(1.0) can0 123##G00", FdData),
            ("(1.0) can0 123##1001", FdData),
            ("(1.0) can0 123##1001122334455667788AA", FdData),
            ("(1.0) can0 123##10011223344556677889", FdData),
            ("(1.0) can0 123#00 X", Trailing),
            ("(1.0) waytoolonginterface 123#00", Iface),
        ] {
            assert_eq!(parse_line(line), Err(want), "{line}");
        }
    }

    const LOG: &str =
        "(0.1) can0 123#00\n(0.2) can0 12#00\n\n(0.3) can0 124#R\n(0.4) can0 125#01\n";

    #[test]
    fn strict_stops_at_file_and_line() {
        let mut r = LogReader::new(LOG.as_bytes(), "x.log", Policy::Strict);
        assert!(r.next_record().expect("line 1").is_some());
        let e = r.next_record().expect_err("line 2");
        assert_eq!(
            e.to_string(),
            "x.log:2: bad ID, expected 3 hex digits (standard, ≤ 7FF) or 8 (extended, ≤ 1FFFFFFF): `(0.2) can0 12#00`"
        );
    }

    #[test]
    fn skip_counts_and_goes_on() {
        let mut r = LogReader::new(LOG.as_bytes(), "x.log", Policy::Skip);
        let frames: Vec<_> = r.by_ref().collect::<Result<_, _>>().expect("no error");
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].frame.id, 0x125);
        assert_eq!(r.skipped.malformed, 1);
        assert_eq!(r.skipped.remote, 1);
        assert!(matches!(
            r.first_error,
            Some(LogError::Malformed { line: 2, .. })
        ));
    }

    #[test]
    fn merge_is_time_ordered_and_stable() {
        let a: Vec<_> = ["(1.0) a 001#", "(2.0) a 002#", "(2.0) a 003#"]
            .iter()
            .map(|l| frame(l))
            .collect();
        let b: Vec<_> = ["(0.5) b 101#", "(2.0) b 102#", "(9.0) b 103#"]
            .iter()
            .map(|l| frame(l))
            .collect();
        let ids: Vec<u32> = merge(&a, &b).iter().map(|r| r.frame.id).collect();
        assert_eq!(ids, [0x101, 0x001, 0x002, 0x003, 0x102, 0x103]);
    }
}
