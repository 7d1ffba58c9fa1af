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

/// One formatted line (without the newline).
pub fn format_line(seconds: f64, level: Level, target: &str, message: &str) -> String {
    let target = target
        .strip_prefix("runtime::")
        .or_else(|| target.strip_prefix("excavator::"))
        .unwrap_or(target);
    format!("{seconds:>12.6} {:<5} {target}: {message}", level.as_str())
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
        let line = format_line(t, r.level(), r.target(), &r.args().to_string());
        // A closed stderr cannot be reported anywhere; drop the line.
        let _ = writeln!(std::io::stderr().lock(), "{line}");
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

    #[test]
    fn line_format_is_compact() {
        let l = format_line(1.5, Level::Warn, "runtime::supervisor", "active -> hold");
        assert_eq!(l, "    1.500000 WARN  supervisor: active -> hold");
        let l = format_line(0.25, Level::Info, "excavator::stream::deadline", "mlockall");
        assert_eq!(l, "    0.250000 INFO  stream::deadline: mlockall");
    }
}
