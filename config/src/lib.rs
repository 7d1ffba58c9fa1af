//! # excavator-config
//!
//! Host-side loader for the data in `config/`: `machine.toml`, `soils.toml`
//! `runtime.toml` and `scenarios/*.toml`. It turns them into planner-core's plain parameter
//! structs and rejects bad values with an error that names the file, the key,
//! the value and the allowed range. Unknown keys are rejected too
//! (`deny_unknown_fields`), so a misspelt setting never silently falls back
//! to a default.
//!
//! Start with [`load_machine`], [`load_soils`] and [`load_scenario`], or
//! [`Config::load`] for the whole directory.

mod check;
mod machine;
mod runtime;
mod scenario;

use std::fmt;
use std::path::{Path, PathBuf};

pub use machine::{load_machine, parse_machine};
pub use runtime::{
    load_runtime, parse_runtime, CanInterface, CanSettings, CycleSettings, IpcSettings, PlanMode,
    PlannerSettings, RuntimeConfig, StreamSettings, SupervisorSettings,
};
pub use scenario::{
    load_scenario, load_soils, parse_scenario, parse_soils, InitialClaim, Scenario, Soils,
    StatedValues,
};

/// Why a configuration file was rejected.
#[derive(Debug)]
pub enum ConfigError {
    /// The file could not be read.
    Io {
        /// The file.
        file: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key, a missing key or a value of the wrong
    /// type (the message is the TOML parser's and names the key).
    Parse {
        /// The file.
        file: String,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A value that parses but is out of its allowed range.
    Invalid {
        /// The file.
        file: String,
        /// Dotted key, e.g. `boom.q_min`.
        key: String,
        /// The offending value as written.
        value: String,
        /// What would have been accepted.
        allowed: String,
    },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Io { file, source } => write!(f, "{file}: cannot read: {source}"),
            ConfigError::Parse { file, message } => write!(f, "{file}: {message}"),
            ConfigError::Invalid {
                file,
                key,
                value,
                allowed,
            } => write!(f, "{file}: {key} = {value} is invalid: allowed {allowed}"),
        }
    }
}

impl std::error::Error for ConfigError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ConfigError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

impl ConfigError {
    /// The dotted key of an [`ConfigError::Invalid`] error.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

pub(crate) fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        file: path.display().to_string(),
        source,
    })
}

pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        file: file.to_string(),
        message: e.to_string().trim_end().replace('\n', " | "),
    })
}

/// The `config/` directory of this repository, or `$EXCAVATOR_CONFIG` if set.
pub fn default_config_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("EXCAVATOR_CONFIG") {
        return PathBuf::from(dir);
    }
    // Works from any crate of the workspace, from tests and from benches.
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.to_path_buf()
}

/// Machine and soils of one configuration directory.
#[derive(Debug, Clone)]
pub struct Config {
    /// Directory the files came from.
    pub dir: PathBuf,
    /// `machine.toml`.
    pub machine: planner_core::params::MachineParams,
    /// `soils.toml`.
    pub soils: Soils,
}

impl Config {
    /// Loads `machine.toml` and `soils.toml` from `dir`.
    pub fn load(dir: &Path) -> Result<Self, ConfigError> {
        Ok(Self {
            dir: dir.to_path_buf(),
            machine: load_machine(&dir.join("machine.toml"))?,
            soils: load_soils(&dir.join("soils.toml"))?,
        })
    }

    /// Loads the repository's own `config/`.
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load(&default_config_dir())
    }

    /// Loads `scenarios/<name>.toml` (or a path, if `name` has a `/` or ends in `.toml`).
    pub fn scenario(&self, name: &str) -> Result<Scenario, ConfigError> {
        let path = if name.contains('/') || name.ends_with(".toml") {
            PathBuf::from(name)
        } else {
            self.dir.join("scenarios").join(format!("{name}.toml"))
        };
        load_scenario(&path, &self.soils)
    }

    /// Loads `runtime.toml` (the onboard process's settings) from the same
    /// directory, its dump pose checked against this machine.
    pub fn runtime(&self) -> Result<RuntimeConfig, ConfigError> {
        load_runtime(&self.dir.join("runtime.toml"), &self.machine)
    }

    /// Every scenario file in `scenarios/`, sorted by name.
    pub fn scenario_paths(&self) -> Result<Vec<PathBuf>, ConfigError> {
        let dir = self.dir.join("scenarios");
        let entries = std::fs::read_dir(&dir).map_err(|source| ConfigError::Io {
            file: dir.display().to_string(),
            source,
        })?;
        let mut out: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        out.sort();
        Ok(out)
    }
}
