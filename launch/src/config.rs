//! The stack configuration read by the launcher: one TOML file with a table per process.
//!
//! ```toml
//! name = "head-on"            # trial name, used in the MCAP file name
//! [logger]                    # onav-logger: present = started (the logger is restarted if it dies)
//! flush_ms = 100
//! [loop]                      # onav-loop: always started; its table is passed to it as its own config
//! rate_hz = 100
//! [ingest]                    # onav-ingest: present = started (restarted if it dies)
//! port = 51001
//! [sim]                       # onav-sim live: present = started (the virtual lab)
//! scenario = "scenarios/head-on.toml"
//! [replay]                    # onav-replay play: present = a logged trial is the source,
//! file = "trials/t.mcap"      #   started in place of ingest and the sim (keys: onav_replay::play)
//! [view]                      # onav-view: present = started (Foxglove live, ws://127.0.0.1:8765)
//! ```
//!
//! With a `[replay]` table the stack replays: `onav-replay play` is started as the mocap source
//! and `[ingest]` and `[sim]` are not started (so a lab config plus a `[replay]` table feeds a
//! logged trial through the lab's loop and logger). The table is handed to replay as its own
//! file and judged by replay's own parser. A `[drive]` that is enabled is refused with it: a
//! replayed trial must never drive a robot. When replay reaches the end of its file (without
//! `loop`) the trial is over and the stack stops in order.
//!
//! Each process table is written to its own file in the run folder and handed to the process with
//! `--config`; values of the keys that name files (`scenario`, `file`, `out`) are made absolute against the
//! stack file's folder first, so relative paths mean what they say in the stack file.

use std::path::{Path, PathBuf};

/// A stack configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{path}: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (names the line and key).
        source: toml::de::Error,
    },
    /// A key is missing or has the wrong type.
    #[error("{path}: {field}: {problem}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The key, dotted.
        field: String,
        /// What is wrong.
        problem: String,
    },
}

/// The processes a stack configuration starts, with their tables.
#[derive(Clone, Debug)]
pub struct StackConfig {
    /// Where the configuration came from.
    pub path: PathBuf,
    /// The trial name.
    pub name: String,
    /// The whole file, for the logger's attachment.
    pub text: String,
    /// The `[loop]` table.
    pub loop_table: toml::Table,
    /// The `[logger]` table, if the logger is to run.
    pub logger: Option<toml::Table>,
    /// The `[ingest]` table, if ingest is to run.
    pub ingest: Option<toml::Table>,
    /// The `[sim]` table, if the sim lab is to run.
    pub sim: Option<toml::Table>,
    /// The `[drive]` table, if a robot drive is to run and `enabled = true`.
    pub drive: Option<toml::Table>,
    /// The `[replay]` table, if a logged trial is the mocap source (then ingest and the sim
    /// are not started).
    pub replay: Option<toml::Table>,
    /// The `[view]` table, if the live viewer is to run.
    pub view: Option<toml::Table>,
}

const KNOWN: [&str; 9] = [
    "name",
    "logger",
    "loop",
    "ingest",
    "sim",
    "drive",
    "replay",
    "view",
    "description",
];

/// Keys whose string values are file paths, made absolute against the stack file's folder.
const PATH_KEYS: [&str; 3] = ["scenario", "file", "out"];

fn absolutise(table: &mut toml::Table, base: &Path) {
    for (key, value) in table.iter_mut() {
        match value {
            toml::Value::String(s) if PATH_KEYS.contains(&key.as_str()) => {
                let p = Path::new(s.as_str());
                if p.is_relative() {
                    *s = base.join(p).to_string_lossy().into_owned();
                }
            }
            toml::Value::Table(t) => absolutise(t, base),
            _ => {}
        }
    }
}

impl StackConfig {
    /// Parses a stack configuration from text (`path` names it in errors and anchors relative paths).
    pub fn parse(path: &Path, text: &str) -> Result<StackConfig, ConfigError> {
        let table: toml::Table = toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        let field = |field: &str, problem: &str| ConfigError::Field {
            path: path.to_path_buf(),
            field: field.to_string(),
            problem: problem.to_string(),
        };
        for key in table.keys() {
            if !KNOWN.contains(&key.as_str()) {
                return Err(field(
                    key,
                    "unknown key (known: name, logger, loop, ingest, sim, drive, replay, view)",
                ));
            }
        }
        let name = match table.get("name") {
            Some(toml::Value::String(s))
                if !s.is_empty()
                    && s.chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') =>
            {
                s.clone()
            }
            Some(_) => {
                return Err(field(
                    "name",
                    "must be a non-empty string of letters, digits, - and _",
                ))
            }
            None => return Err(field("name", "missing")),
        };
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let base = std::fs::canonicalize(&base).unwrap_or(base);
        let take = |key: &str| -> Result<Option<toml::Table>, ConfigError> {
            match table.get(key) {
                None => Ok(None),
                Some(toml::Value::Table(t)) => {
                    let mut t = t.clone();
                    absolutise(&mut t, &base);
                    Ok(Some(t))
                }
                Some(_) => Err(field(key, "must be a table")),
            }
        };
        let loop_table = take("loop")?
            .ok_or_else(|| field("loop", "missing: the stack needs a [loop] table"))?;
        let drive =
            take("drive")?.filter(|t| matches!(t.get("enabled"), Some(toml::Value::Boolean(true))));
        let ingest = take("ingest")?;
        let sim = take("sim")?;
        let replay = take("replay")?;
        if ingest.is_none() && sim.is_none() && replay.is_none() {
            return Err(field(
                "ingest",
                "missing: a stack needs a mocap source ([ingest], [sim] or [replay])",
            ));
        }
        if replay.is_some() && drive.is_some() {
            return Err(field(
                "drive",
                "a stack with [replay] must not drive a robot: set [drive] enabled = false",
            ));
        }
        Ok(StackConfig {
            path: path.to_path_buf(),
            name,
            text: text.to_string(),
            loop_table,
            logger: take("logger")?,
            ingest,
            sim,
            drive,
            replay,
            view: take("view")?,
        })
    }

    /// Reads and parses a stack configuration file.
    pub fn load(path: &Path) -> Result<StackConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        StackConfig::parse(path, &text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stack_needs_a_name_a_loop_and_a_source() {
        let p = Path::new("/tmp/x/stack.toml");
        assert!(StackConfig::parse(p, "[loop]\n[sim]\n")
            .expect_err("refused")
            .to_string()
            .contains("name"));
        assert!(StackConfig::parse(p, "name = \"a\"\n[sim]\n")
            .expect_err("refused")
            .to_string()
            .contains("loop"));
        assert!(StackConfig::parse(p, "name = \"a\"\n[loop]\n")
            .expect_err("refused")
            .to_string()
            .contains("ingest"));
        assert!(
            StackConfig::parse(p, "name = \"a\"\nlop = 1\n[loop]\n[sim]\n")
                .expect_err("refused")
                .to_string()
                .contains("lop")
        );
        let ok = StackConfig::parse(
            p,
            "name = \"a\"\n[loop]\n[sim]\nscenario = \"s.toml\"\n[drive]\nenabled = false\n",
        )
        .expect("ok");
        assert!(ok.drive.is_none());
        let scenario = ok.sim.expect("ok")["scenario"]
            .as_str()
            .expect("ok")
            .to_string();
        assert!(Path::new(&scenario).is_absolute(), "{scenario}");
    }

    #[test]
    fn a_replay_table_is_a_source_and_never_drives() {
        let p = Path::new("/tmp/x/stack.toml");
        let ok = StackConfig::parse(p, "name = \"r\"\n[loop]\n[replay]\nfile = \"t.mcap\"\n")
            .expect("a replay stack");
        let file = ok.replay.expect("replay")["file"]
            .as_str()
            .expect("file")
            .to_string();
        assert!(Path::new(&file).is_absolute(), "{file}");
        let err = StackConfig::parse(
            p,
            "name = \"r\"\n[loop]\n[replay]\nfile = \"t.mcap\"\n[drive]\nenabled = true\n",
        )
        .expect_err("refused")
        .to_string();
        assert!(err.contains("drive") && err.contains("replay"), "{err}");
    }
}
