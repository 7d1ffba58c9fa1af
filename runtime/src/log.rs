//! Compact, defmt-style logging for the `log` facade: one line per record,
//! `<seconds since start> <LEVEL> <target>: <message>` on stderr, e.g.
//!
//! ```text
//!     0.000412 INFO  supervisor: init -> ready (all 4 axes report, no faults)
//!    12.310055 WARN  stream: SCHED_FIFO 80 refused (EPERM): running without real-time priority
//! ```
//!
//! The timestamp is monotonic (`Instant` since [`init`]). The level comes
//! from the command line (`--log-level`) or else `RUST_LOG`, which takes a
//! level (`debug`) or comma-separated `target=level` rules
//! (`info,runtime::stream=debug`); the longest matching target prefix wins.
//! `runtime::` (explicit targets) and `excavator::` (module paths of the
//! binary) are stripped from targets to keep the lines short.
//!
//! A record is formatted into a [`LINE_CAPACITY`]-byte buffer on the stack
//! and written to stderr in one call, so logging never touches the heap:
//! the streaming thread may log (an operator command it ignores) without
//! breaking its no-allocation rule. A longer line is cut at a character
//! boundary and ends in `...`.

use core::fmt;
use std::io::Write;
use std::sync::OnceLock;
use std::time::Instant;

use log::{Level, LevelFilter, Log, Metadata, Record};

/// A `target=level` rule (an empty target matches everything).
#[derive(Debug, Clone, PartialEq, Eq)]
struct Rule {
    target: String,
    level: LevelFilter,
}

/// Parsed filter: rules sorted longest target first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Filter {
    rules: Vec<Rule>,
}

impl Filter {
    /// Parses `"info"`, `"warn,runtime::stream=debug"`, ... An unknown
    /// level is an error naming it.
    pub fn parse(spec: &str) -> Result<Self, String> {
        let mut rules = Vec::new();
        for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (target, level) = match part.split_once('=') {
                Some((t, l)) => (t.trim().to_string(), l.trim()),
                None => (String::new(), part),
            };
            let level: LevelFilter = level.parse().map_err(|_| {
                format!("log level {level:?} is not one of off, error, warn, info, debug, trace")
            })?;
            rules.push(Rule { target, level });
        }
        if !rules.iter().any(|r| r.target.is_empty()) {
            rules.push(Rule {
                target: String::new(),
                level: LevelFilter::Info,
            });
        }
        rules.sort_by_key(|r| std::cmp::Reverse(r.target.len()));
        Ok(Self { rules })
    }

    /// The level that applies to `target`.
    pub fn level_for(&self, target: &str) -> LevelFilter {
        self.rules
            .iter()
            .find(|r| target.starts_with(&r.target))
            .map_or(LevelFilter::Info, |r| r.level)
    }

    /// The most verbose level of any rule.
    pub fn max(&self) -> LevelFilter {
        self.rules
            .iter()
            .map(|r| r.level)
            .max()
            .unwrap_or(LevelFilter::Info)
    }
}

struct Logger {
    start: Instant,
    filter: Filter,
}

/// Bytes of one log line, newline included; the rest of a longer line is
/// cut.
pub const LINE_CAPACITY: usize = 512;

/// Marks a cut line.
const CUT: &[u8] = b"...";

/// One log line being formatted, on the stack.
pub struct Line {
    bytes: [u8; LINE_CAPACITY],
    len: usize,
    cut: bool,
}

impl Line {
    /// Formats `<seconds> <LEVEL> <target>: <message>` and the newline.
    pub fn format(seconds: f64, level: Level, target: &str, message: fmt::Arguments<'_>) -> Self {
        let target = target
            .strip_prefix("runtime::")
            .or_else(|| target.strip_prefix("excavator::"))
            .unwrap_or(target);
        let mut line = Self {
            bytes: [0; LINE_CAPACITY],
            len: 0,
            cut: false,
        };
        // `write_str` below never fails, so neither does the formatting.
        let _ = fmt::write(
            &mut line,
            format_args!("{seconds:>12.6} {:<5} {target}: {message}", level.as_str()),
        );
        line.finish();
        line
    }

    /// The line, newline included.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    /// The line without its newline (lossless: only whole characters are
    /// kept).
    #[cfg(test)]
    pub fn text(&self) -> &str {
        core::str::from_utf8(&self.bytes[..self.len - 1]).unwrap_or("")
    }

    /// Ends the line: `...` where it was cut, then the newline.
    fn finish(&mut self) {
        let room = LINE_CAPACITY - 1;
        if self.cut {
            // `len` is a character boundary; so is every start byte before it.
            let mut end = (room - CUT.len()).min(self.len);
            while end > 0 && !is_char_start(self.bytes[end]) {
                end -= 1;
            }
            self.bytes[end..end + CUT.len()].copy_from_slice(CUT);
            self.len = end + CUT.len();
        }
        self.bytes[self.len] = b'\n';
        self.len += 1;
    }
}

/// Whether `b` begins a UTF-8 character (is not a continuation byte).
fn is_char_start(b: u8) -> bool {
    b & 0xC0 != 0x80
}

impl fmt::Write for Line {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        // Nothing after a cut: a shorter piece that would still fit must
        // not follow the characters that did not.
        if self.cut {
            return Ok(());
        }
        // One byte stays free for the newline.
        let room = LINE_CAPACITY - 1 - self.len;
        let mut take = s.len().min(room);
        if take < s.len() {
            self.cut = true;
            while take > 0 && !s.is_char_boundary(take) {
                take -= 1;
            }
        }
        self.bytes[self.len..self.len + take].copy_from_slice(&s.as_bytes()[..take]);
        self.len += take;
        Ok(())
    }
}

impl Log for Logger {
    fn enabled(&self, m: &Metadata<'_>) -> bool {
        m.level() <= self.filter.level_for(m.target())
    }

    fn log(&self, r: &Record<'_>) {
        if !self.enabled(r.metadata()) {
            return;
        }
        let t = self.start.elapsed().as_secs_f64();
        let line = Line::format(t, r.level(), r.target(), *r.args());
        // A closed stderr cannot be reported anywhere; drop the line.
        let _ = std::io::stderr().lock().write_all(line.as_bytes());
    }

    fn flush(&self) {
        let _ = std::io::stderr().flush();
    }
}

static LOGGER: OnceLock<Logger> = OnceLock::new();

/// Installs the logger: `cli_level` if given, else `RUST_LOG`, else
/// `default`. A second call keeps the first logger.
pub fn init(cli_level: Option<&str>, default: &str) -> Result<(), String> {
    let spec = match cli_level {
        Some(s) => s.to_string(),
        None => std::env::var("RUST_LOG").unwrap_or_else(|_| default.into()),
    };
    let filter = Filter::parse(&spec).map_err(|e| match cli_level {
        Some(_) => format!("--log-level: {e}"),
        None => format!("RUST_LOG: {e}"),
    })?;
    let max = filter.max();
    let logger = LOGGER.get_or_init(|| Logger {
        start: Instant::now(),
        filter,
    });
    if log::set_logger(logger).is_ok() {
        log::set_max_level(max);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filter_rules_longest_prefix_wins() {
        let f = Filter::parse("warn, runtime::stream=debug,runtime=info").unwrap();
        assert_eq!(f.level_for("runtime::stream::deadline"), LevelFilter::Debug);
        assert_eq!(f.level_for("runtime::supervisor"), LevelFilter::Info);
        assert_eq!(f.level_for("iceoryx2"), LevelFilter::Warn);
        assert_eq!(f.max(), LevelFilter::Debug);
        assert_eq!(Filter::parse("").unwrap().level_for("x"), LevelFilter::Info);
    }

    #[test]
    fn bad_level_is_an_error_naming_it() {
        let e = Filter::parse("runtime=loud").unwrap_err();
        assert!(e.contains("\"loud\""), "{e}");
    }

    fn line(seconds: f64, level: Level, target: &str, message: &str) -> String {
        Line::format(seconds, level, target, format_args!("{message}"))
            .text()
            .to_string()
    }

    #[test]
    fn line_format_is_compact() {
        let l = line(1.5, Level::Warn, "runtime::supervisor", "active -> hold");
        assert_eq!(l, "    1.500000 WARN  supervisor: active -> hold");
        let l = line(0.25, Level::Info, "excavator::stream::deadline", "mlockall");
        assert_eq!(l, "    0.250000 INFO  stream::deadline: mlockall");
        let l = Line::format(0.0, Level::Info, "x", format_args!("a"));
        assert_eq!(l.as_bytes().last(), Some(&b'\n'));
    }

    #[test]
    fn a_long_line_is_cut_at_a_character_and_marked() {
        // 'ü' is two bytes and '😀' four: cuts land inside them at every
        // offset; the message's pieces come in separate writes.
        for (pad, wide) in (0..4).flat_map(|p| [(p, "ü"), (p, "😀")]) {
            let message = format!("{}{}", "x".repeat(pad), wide.repeat(300));
            let l = Line::format(
                1.0,
                Level::Warn,
                "runtime::stream",
                format_args!("{message}"),
            );
            assert!(l.as_bytes().len() <= LINE_CAPACITY);
            assert!(l.as_bytes().ends_with(b"...\n"), "{:?}", l.text());
            let text = l.text();
            assert!(text.starts_with("    1.000000 WARN  stream: "), "{text}");
            assert!(text.len() > LINE_CAPACITY - 8, "{}", text.len());
            assert!(!text.contains('\0'), "{text:?}");
            let kept = text.trim_end_matches("...");
            assert!(message.starts_with(kept.split(": ").nth(1).unwrap()));
            // A piece written after the cut does not appear.
            let l = Line::format(
                1.0,
                Level::Warn,
                "runtime::stream",
                format_args!("{message}{}", "z"),
            );
            assert!(!l.text().contains('z'), "{:?}", l.text());
        }
        // Exactly full is not cut.
        let head = "    1.000000 WARN  stream: ".len();
        let exact = "y".repeat(LINE_CAPACITY - 1 - head);
        let l = Line::format(1.0, Level::Warn, "runtime::stream", format_args!("{exact}"));
        assert_eq!(l.as_bytes().len(), LINE_CAPACITY);
        assert!(l.text().ends_with('y'));
    }

    #[test]
    fn formatting_a_line_does_not_allocate() {
        let before = crate::alloc_count::count();
        let pid = 4242_u32;
        let l = Line::format(
            12.5,
            Level::Warn,
            "runtime::stream",
            format_args!("operator command {} from pid {pid} ignored: {}", 9, 0.5),
        );
        let allocs = crate::alloc_count::count() - before;
        assert_eq!(allocs, 0);
        assert!(l.text().ends_with("pid 4242 ignored: 0.5"), "{}", l.text());
    }

    #[test]
    fn logging_a_record_to_stderr_does_not_allocate() {
        let logger = Logger {
            start: Instant::now(),
            filter: Filter::parse("warn").unwrap(),
        };
        let pid = 4242_u32;
        // The first write may set up stderr's lock; count from the second.
        let args = format_args!("test record from pid {pid}, ignore");
        let record = Record::builder()
            .args(args)
            .level(Level::Warn)
            .target("runtime::stream")
            .build();
        logger.log(&record);
        let before = crate::alloc_count::count();
        logger.log(&record);
        logger.log(&Record::builder().args(args).level(Level::Debug).build());
        assert_eq!(crate::alloc_count::count() - before, 0);
    }
}
