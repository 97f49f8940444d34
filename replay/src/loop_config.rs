//! The loop's configuration a trial ran with: the stack config the logger attached to the file
//! (read from the file's head by the logger's [`TrialHead`]), its `[loop]` table, and that
//! table as the loop's own validated [`LoopConfig`].

use std::path::{Path, PathBuf};

use onav_logger::{AttachedFile, ReadError, TrialHead};
use onav_rt_loop::live::{ConfigError, LoopConfig};

/// A trial file holds no usable loop config.
#[derive(Debug, thiserror::Error)]
pub enum LoopConfigError {
    /// The file's head cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// No config file is attached (the logger ran without `--config`).
    #[error("{path} has no attached config: the loop's parameters are unknown (record trials with `onav run`, which attaches the stack config)")]
    NoConfig {
        /// The file.
        path: PathBuf,
    },
    /// The attached config is not TOML.
    #[error("the config attached to {path} ({name}) is not TOML: {detail}")]
    ConfigToml {
        /// The file.
        path: PathBuf,
        /// The attachment's name.
        name: String,
        /// The parse error.
        detail: String,
    },
    /// The attached config has no `[loop]` table.
    #[error("the config attached to {path} ({name}) has no [loop] table")]
    NoLoopTable {
        /// The file.
        path: PathBuf,
        /// The attachment's name.
        name: String,
    },
    /// The `[loop]` table is refused by the loop's own validation.
    #[error("the [loop] table attached to {path}: {error}")]
    LoopConfig {
        /// The file.
        path: PathBuf,
        /// The loop's reason, naming the field.
        error: ConfigError,
    },
}

/// The attached config parsed as TOML.
pub fn config_table(head: &TrialHead) -> Result<(&AttachedFile, toml::Table), LoopConfigError> {
    let config = head.config().ok_or_else(|| LoopConfigError::NoConfig {
        path: head.path.clone(),
    })?;
    let text = String::from_utf8_lossy(&config.data);
    let table: toml::Table = toml::from_str(&text).map_err(|e| LoopConfigError::ConfigToml {
        path: head.path.clone(),
        name: config.name.clone(),
        detail: e.to_string(),
    })?;
    Ok((config, table))
}

/// The `[loop]` table of the attached config.
pub fn loop_table(head: &TrialHead) -> Result<toml::Table, LoopConfigError> {
    let (config, mut table) = config_table(head)?;
    match table.remove("loop") {
        Some(toml::Value::Table(t)) => Ok(t),
        _ => Err(LoopConfigError::NoLoopTable {
            path: head.path.clone(),
            name: config.name.clone(),
        }),
    }
}

/// The loop's configuration as it ran (the attached config's `[loop]` table, validated).
pub fn loop_config(head: &TrialHead) -> Result<LoopConfig, LoopConfigError> {
    loop_config_of(&loop_table(head)?).map_err(|error| LoopConfigError::LoopConfig {
        path: head.path.clone(),
        error,
    })
}

/// The loop's configuration of the trial file at `path` (its head only is read).
pub fn loop_config_of_file(path: &Path) -> Result<LoopConfig, LoopConfigError> {
    loop_config(&TrialHead::read(path)?)
}

/// A `[loop]` table as a validated [`LoopConfig`].
pub fn loop_config_of(table: &toml::Table) -> Result<LoopConfig, ConfigError> {
    let text = toml::to_string(table).map_err(|e| ConfigError::Parse(e.to_string()))?;
    LoopConfig::from_toml_str(&text)
}
