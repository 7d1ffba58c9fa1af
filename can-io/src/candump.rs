//! candump log files: `(1700000000.123456) can0 18FF2021#0102030405060708`.
//!
//! This is the format of `candump -l` / `candump -L`, read by can-utils
//! (`canplayer`, `log2asc`) and python-can (`can.CanutilsLogReader`, or
//! `can.LogReader` on a `.log` file). Extended IDs are written with 8 hex
//! digits, standard ones with 3, remote frames as `ID#R`, bus events as
//! SocketCAN error frames (`20000040#0000000000000000` is bus-off), exactly
//! as candump records them.

use crate::frame::{Frame, Timestamp};
use crate::transport::{err, BusEvent, CanTransport, Received, Rx};
use embedded_can::{ExtendedId, Frame as _, Id, StandardId};
use std::io::{self, BufRead, Write};
use std::time::Duration;

/// Formats one log line (without the newline).
pub fn format_line(iface: &str, r: &Received) -> String {
    let us = r.at.as_micros();
    let mut s = format!("({}.{:06}) {iface} ", us / 1_000_000, us % 1_000_000);
    match r.rx {
        Rx::Frame(f) => s.push_str(&format!("{f:?}")),
        Rx::Bus(ev) => {
            let (class, data) = ev.to_error_frame();
            s.push_str(&format!("{:08X}#", class | err::FLAG));
            for b in data {
                s.push_str(&format!("{b:02X}"));
            }
        }
    }
    s
}

/// A log line that could not be parsed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParseError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong.
    pub reason: &'static str,
}

impl std::fmt::Display for ParseError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "candump line {}: {}", self.line, self.reason)
    }
}

impl std::error::Error for ParseError {}

/// One parsed log entry.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Entry {
    /// Interface name as logged.
    pub iface: String,
    /// Timestamp and content.
    pub received: Received,
}

/// Parses one log line. `line_no` is only used in the error.
pub fn parse_line(line: &str, line_no: usize) -> Result<Entry, ParseError> {
    let e = |reason| ParseError {
        line: line_no,
        reason,
    };
    let mut parts = line.split_whitespace();
    let ts = parts.next().ok_or(e("empty line"))?;
    let iface = parts.next().ok_or(e("missing interface"))?;
    let body = parts.next().ok_or(e("missing frame"))?;
    let ts = ts
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or(e("timestamp not in parentheses"))?;
    let (secs, frac) = ts.split_once('.').ok_or(e("timestamp without fraction"))?;
    if secs.is_empty() || !secs.bytes().all(|b| b.is_ascii_digit()) {
        return Err(e("bad timestamp seconds"));
    }
    let secs: u64 = secs.parse().map_err(|_| e("bad timestamp seconds"))?;
    if frac.len() != 6 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return Err(e("timestamp fraction must have 6 digits"));
    }
    let micros: u64 = frac.parse().map_err(|_| e("bad timestamp fraction"))?;
    let at = Timestamp(secs.saturating_mul(1_000_000).saturating_add(micros));
    let (id_s, data_s) = body.split_once('#').ok_or(e("frame without '#'"))?;
    // Digits only: `from_str_radix` would take `+12` as 0x12 (and `+1` as a
    // data byte), turning a damaged line into a different frame.
    if id_s.is_empty() || !id_s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(e("bad identifier"));
    }
    let raw = u32::from_str_radix(id_s, 16).map_err(|_| e("bad identifier"))?;
    let rx = if id_s.len() == 8 && raw & err::FLAG != 0 {
        let data = parse_hex(data_s).ok_or(e("bad error-frame data"))?;
        let mut d8 = [0u8; 8];
        let n = data.len().min(8);
        d8[..n].copy_from_slice(&data[..n]);
        Rx::Bus(BusEvent::from_error_frame(raw, &d8))
    } else {
        let id: Id = match id_s.len() {
            3 => StandardId::new(raw as u16)
                .ok_or(e("standard id above 0x7FF"))?
                .into(),
            8 => ExtendedId::new(raw)
                .ok_or(e("extended id above 29 bits"))?
                .into(),
            _ => return Err(e("identifier must have 3 or 8 hex digits")),
        };
        let frame = if let Some(dlc) = data_s.strip_prefix('R') {
            let dlc = if dlc.is_empty() {
                0
            } else if dlc.bytes().all(|b| b.is_ascii_digit()) {
                dlc.parse().map_err(|_| e("bad remote dlc"))?
            } else {
                return Err(e("bad remote dlc"));
            };
            Frame::new_remote(id, dlc).ok_or(e("remote dlc above 8"))?
        } else {
            let data = parse_hex(data_s).ok_or(e("bad data hex"))?;
            Frame::new(id, &data).ok_or(e("more than 8 data bytes"))?
        };
        Rx::Frame(frame)
    };
    Ok(Entry {
        iface: iface.to_string(),
        received: Received { at, rx },
    })
}

/// Hex bytes, two ASCII hex digits each: `from_str_radix` alone would also
/// take a sign (`+1` parses as 0x01), which candump never writes.
fn parse_hex(s: &str) -> Option<Vec<u8>> {
    if s.len() % 2 != 0 || s.len() > 16 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

/// Reads a candump log entry by entry (blank lines are skipped).
#[derive(Debug)]
pub struct Reader<R> {
    lines: io::Lines<R>,
    line_no: usize,
}

impl<R: BufRead> Reader<R> {
    /// Wraps a buffered reader.
    pub fn new(r: R) -> Self {
        Self {
            lines: r.lines(),
            line_no: 0,
        }
    }
}

/// An I/O or parse failure while reading a log.
#[derive(Debug)]
pub enum ReadError {
    /// Reading failed.
    Io(io::Error),
    /// A line is malformed.
    Parse(ParseError),
}

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadError::Io(e) => write!(f, "reading candump log: {e}"),
            ReadError::Parse(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for ReadError {}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Entry, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let line = match self.lines.next()? {
                Ok(l) => l,
                Err(e) => return Some(Err(ReadError::Io(e))),
            };
            self.line_no += 1;
            if line.trim().is_empty() {
                continue;
            }
            return Some(parse_line(&line, self.line_no).map_err(ReadError::Parse));
        }
    }
}

/// Wraps a transport and appends everything it sends and receives to a
/// candump log.
///
/// A failing log never disturbs the bus traffic: write errors are counted
/// ([`io_errors`](Self::io_errors)) and logged once via `log`, and the
/// frame still goes out / comes in. Sent frames are stamped with the
/// transport's clock at send time.
#[derive(Debug)]
pub struct Recorder<T, W: Write> {
    inner: T,
    out: W,
    iface: String,
    io_errors: u64,
    lines: u64,
}

impl<T: CanTransport, W: Write> Recorder<T, W> {
    /// Records `inner` under interface name `iface` (e.g. "can0", "inproc").
    pub fn new(inner: T, out: W, iface: &str) -> Self {
        Self {
            inner,
            out,
            iface: iface.to_string(),
            io_errors: 0,
            lines: 0,
        }
    }

    /// Lines written so far.
    pub fn lines(&self) -> u64 {
        self.lines
    }

    /// Failed writes so far.
    pub fn io_errors(&self) -> u64 {
        self.io_errors
    }

    /// Flushes the log.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// The wrapped transport.
    pub fn inner(&mut self) -> &mut T {
        &mut self.inner
    }

    /// Flushes and returns the transport and the writer.
    pub fn into_parts(mut self) -> (T, W) {
        let _ = self.out.flush();
        (self.inner, self.out)
    }

    fn log(&mut self, r: &Received) {
        let line = format_line(&self.iface, r);
        match writeln!(self.out, "{line}") {
            Ok(()) => self.lines += 1,
            Err(e) => {
                if self.io_errors == 0 {
                    log::warn!(
                        "candump recorder on {}: {e}; further errors only counted",
                        self.iface
                    );
                }
                self.io_errors += 1;
            }
        }
    }
}

impl<T: CanTransport, W: Write> CanTransport for Recorder<T, W> {
    type Error = T::Error;

    fn send(&mut self, frame: &Frame) -> Result<(), T::Error> {
        let at = self.inner.now();
        self.inner.send(frame)?;
        self.log(&Received {
            at,
            rx: Rx::Frame(*frame),
        });
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Received>, T::Error> {
        let r = self.inner.recv_timeout(timeout)?;
        if let Some(r) = &r {
            self.log(r);
        }
        Ok(r)
    }

    fn try_recv(&mut self) -> Result<Option<Received>, T::Error> {
        let r = self.inner.try_recv()?;
        if let Some(r) = &r {
            self.log(r);
        }
        Ok(r)
    }

    fn now(&self) -> Timestamp {
        self.inner.now()
    }
}
