//! Command-line interface: argument types and dispatch.

mod bench;
mod check;
mod command;
mod demo;
mod inspect;
mod ipc;
mod monitor;
mod plan;
mod plot_plan;
pub(crate) mod run;
mod sim;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// The onboard planning and control process of the autonomous excavator.
#[derive(Debug, Parser)]
#[command(name = "excavator", version, about)]
pub struct Cli {
    /// Configuration directory (machine.toml, soils.toml, scenarios/);
    /// default: the repository's config/ or $EXCAVATOR_CONFIG.
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
    /// Log level or `target=level` rules (off, error, warn, info, debug,
    /// trace); default: $RUST_LOG, else info.
    #[arg(long, global = true)]
    pub log_level: Option<String>,
    #[command(subcommand)]
    pub command: Command,
}

/// What to do.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Evaluate the model by hand: forward kinematics or inverse dynamics, as JSON.
    #[command(subcommand)]
    Inspect(inspect::Inspect),
    /// Run the hydraulic plant and its four valve ECUs on a CAN interface (hil-sim).
    Sim(sim::SimArgs),
    /// Check a scenario's initial trajectory or a plan on a 1 ms grid: every constraint family's value, limit and margin, and the torque cost.
    Check(check::CheckArgs),
    /// Plan a scenario with the SQP solver, check the plan on the 1 ms grid, and write its JSON report and figures (or an experiment's comparison figure).
    Plan(plan::PlanArgs),
    /// Publish demo plan, state and status samples on the iceoryx2 services (for monitors).
    IpcPublish(ipc::IpcPublishArgs),
    /// The onboard dig-cycle loop on a CAN interface (inproc: with the simulated machine in this process).
    Run(run::RunArgs),
    /// The main job in one process: runtime + simulated machine on the in-process bus, N dig cycles, table and SVG figures.
    Demo(demo::DemoArgs),
    /// Measure the streaming loop: period error, deadline misses, setpoint-to-CAN-write latency, replan time in the loop vs standalone.
    BenchStream(bench::BenchArgs),
    /// Show the live plan, state and status of a running `excavator run` (iceoryx2), redrawn in place.
    Monitor(monitor::MonitorArgs),
    /// Send an operator command (stop, resume, reset) to a running `excavator run` (iceoryx2) and report what the supervisor did.
    #[command(name = "command")]
    Operator(command::CommandArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), String> {
    // The demo shows a progress line and a table: only warnings by default.
    let default = if matches!(cli.command, Command::Demo(_)) {
        "warn"
    } else {
        "info"
    };
    crate::log::init(cli.log_level.as_deref(), default)?;
    let dir = cli
        .config
        .clone()
        .unwrap_or_else(excavator_config::default_config_dir);
    let config = excavator_config::Config::load(&dir).map_err(|e| e.to_string())?;
    match cli.command {
        Command::Inspect(cmd) => inspect::run(&config, cmd),
        Command::Sim(args) => sim::run(&config, args),
        Command::Check(args) => check::run(&config, args),
        Command::Plan(args) => plan::run(&config, args),
        Command::IpcPublish(args) => ipc::run(&config, args),
        Command::Monitor(args) => monitor::run(&config, args),
        Command::Operator(args) => command::run(&config, args),
        Command::Run(args) => run::run(&config, args),
        Command::Demo(args) => demo::run(&config, args),
        Command::BenchStream(args) => bench::run(&config, args),
    }
}

/// A setpoint rate given as `flag` on the command line, Hz, checked
/// against the range runtime.toml's `stream.rate_hz` allows (NaN is
/// outside it).
pub fn stream_rate_hz(flag: &str, r: f64) -> Result<f64, String> {
    use excavator_config::StreamSettings;
    let (lo, hi) = (StreamSettings::MIN_RATE_HZ, StreamSettings::MAX_RATE_HZ);
    if (lo..=hi).contains(&r) {
        Ok(r)
    } else {
        Err(format!("{flag} {r}: allowed [{lo}, {hi}]"))
    }
}

/// Parses `"a,b,c"` into exactly `N` finite numbers; the message names what
/// was expected so clap can prefix it with the argument's name.
pub fn parse_vector<const N: usize>(s: &str, what: &str) -> Result<[f64; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!(
            "expected {N} comma-separated numbers ({what}), got {}",
            parts.len()
        ));
    }
    let mut out = [0.0; N];
    for (i, p) in parts.iter().enumerate() {
        let v: f64 = p
            .parse()
            .map_err(|_| format!("entry {i} ({p:?}) is not a number ({what})"))?;
        if !v.is_finite() {
            return Err(format!("entry {i} ({p}) is not finite ({what})"));
        }
        out[i] = v;
    }
    Ok(out)
}

/// A `--json` report, its file created (emptied) before the work starts:
/// a path that cannot be written then fails at once, not after a session of
/// digging or a solve whose report would be lost.
#[derive(Debug)]
pub struct JsonReport {
    path: std::path::PathBuf,
    file: std::fs::File,
}

impl JsonReport {
    /// Creates `path`; the error names `flag` and the path.
    pub fn create(path: &std::path::Path, flag: &str) -> Result<Self, String> {
        let file =
            std::fs::File::create(path).map_err(|e| format!("{flag} {}: {e}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Opens the report of an optional `flag`.
    pub fn create_if(path: Option<&std::path::Path>, flag: &str) -> Result<Option<Self>, String> {
        path.map(|p| Self::create(p, flag)).transpose()
    }

    /// The file's path.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }

    /// Writes `v`, pretty-printed, and a final newline.
    pub fn write(mut self, v: &serde_json::Value) -> Result<(), String> {
        use std::io::Write;
        let text = serde_json::to_string_pretty(v).map_err(|e| e.to_string())?;
        writeln!(self.file, "{text}")
            .and_then(|()| self.file.flush())
            .map_err(|e| format!("{}: {e}", self.path.display()))
    }
}

/// Prints a JSON document to stdout; a closed pipe (`| head`) is not an error.
pub fn print_json(v: &serde_json::Value) -> Result<(), String> {
    use std::io::Write;
    let text = serde_json::to_string_pretty(v).map_err(|e| e.to_string())?;
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}") {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other.map_err(|e| format!("stdout: {e}")),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_command_line_stream_rate_is_held_to_runtime_tomls_range() {
        for r in [10.0, 100.0, 1000.0] {
            assert_eq!(super::stream_rate_hz("--rate-hz", r), Ok(r));
        }
        for r in [f64::NAN, f64::INFINITY, 9.99, 1000.5, -100.0] {
            assert_eq!(
                super::stream_rate_hz("--rate-hz", r),
                Err(format!("--rate-hz {r}: allowed [10, 1000]"))
            );
        }
    }
}
