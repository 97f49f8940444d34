//! The `[view]` table of a stack file: where the live view listens, how much each client may
//! fall behind, and the per-topic rate caps.
//!
//! | key | default | meaning |
//! |---|---|---|
//! | `bind` | `"127.0.0.1"` | address the WebSocket listens on; the protocol has no authentication, so anything wider (`"0.0.0.0"`, a LAN address) must be set here explicitly (prefer an SSH tunnel) |
//! | `port` | `8765` | TCP port (Foxglove's default; 0: any free port, printed in the READY line) |
//! | `client_queue` | `1024` | WebSocket frames queued per client (1 to 2^20); a client that falls further behind loses data frames, counted per client |
//! | `tf_frame_id` | `"world"` | parent frame of the `/tf` transforms (as the logger's `tf_frame_id`) |
//! | `ros_channels` | `true` | also serve `/tf` and `/cmd_vel` (as the logger's `ros_channels`) |
//! | `[view.rate_hz]` | none | per-topic caps, messages per second (e.g. `"/tf" = 30` for a viewer on Wi-Fi); a topic not named is served at its full rate |
//!
//! ```
//! use onav_view::ViewTable;
//! let t = ViewTable::from_toml_str("[rate_hz]\n\"/tf\" = 30\n", "doc").unwrap();
//! assert_eq!(t.bind, "127.0.0.1");
//! assert_eq!(t.port, 8765);
//! assert_eq!(t.rate_hz["/tf"], 30.0);
//! let e = ViewTable::from_toml_str("[rate_hz]\n\"/nope\" = 3\n", "doc").unwrap_err();
//! assert!(e.to_string().starts_with("view.rate_hz./nope: "), "{e}");
//! ```

use std::collections::BTreeMap;
use std::net::IpAddr;
use std::path::{Path, PathBuf};

use onav_logger::schema::Channel;
use serde::{Deserialize, Serialize};

/// Foxglove's default WebSocket port.
pub const DEFAULT_PORT: u16 = 8765;
/// The default bind address: this host only.
pub const DEFAULT_BIND: &str = "127.0.0.1";
/// Default frames queued per client.
pub const DEFAULT_CLIENT_QUEUE: usize = 1024;
/// Most frames a client's queue may hold.
pub const MAX_CLIENT_QUEUE: usize = 1 << 20;
/// Highest rate cap, messages per second.
pub const MAX_RATE_HZ: f64 = 10_000.0;

/// The `[view]` table (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewTable {
    /// Address the WebSocket listens on.
    pub bind: String,
    /// TCP port (0: any free port).
    pub port: u16,
    /// WebSocket frames queued per client before data frames are dropped.
    pub client_queue: usize,
    /// Parent frame of the `/tf` transforms.
    pub tf_frame_id: String,
    /// Also serve `/tf` and `/cmd_vel`.
    pub ros_channels: bool,
    /// Per-topic caps, messages per second.
    pub rate_hz: BTreeMap<String, f64>,
}

impl Default for ViewTable {
    fn default() -> Self {
        ViewTable {
            bind: DEFAULT_BIND.to_owned(),
            port: DEFAULT_PORT,
            client_queue: DEFAULT_CLIENT_QUEUE,
            tf_frame_id: onav_logger::schema::DEFAULT_TF_FRAME.to_owned(),
            ros_channels: true,
            rate_hz: BTreeMap::new(),
        }
    }
}

/// A `[view]` table that cannot be used; the message names the key (`view.<key>: ...`).
#[derive(Debug, thiserror::Error)]
pub enum ViewTableError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The text is not TOML.
    #[error("{origin}: is not TOML: {message}")]
    Toml {
        /// Where the text came from.
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// A key is unknown, of the wrong type, or out of range.
    #[error("view.{key}: {reason}")]
    Key {
        /// The key (dotted below `view`).
        key: String,
        /// What is wrong.
        reason: String,
    },
}

impl ViewTable {
    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), ViewTableError> {
        let bad = |key: &str, reason: String| ViewTableError::Key {
            key: key.to_owned(),
            reason,
        };
        if self.bind.parse::<IpAddr>().is_err() {
            return Err(bad(
                "bind",
                format!("{:?} is not an IP address (e.g. \"127.0.0.1\")", self.bind),
            ));
        }
        if !(1..=MAX_CLIENT_QUEUE).contains(&self.client_queue) {
            return Err(bad(
                "client_queue",
                format!(
                    "{} frames is outside 1 ..= {MAX_CLIENT_QUEUE}",
                    self.client_queue
                ),
            ));
        }
        if self.tf_frame_id.is_empty() {
            return Err(bad("tf_frame_id", "must not be empty".to_owned()));
        }
        for (topic, hz) in &self.rate_hz {
            let key = format!("rate_hz.{topic}");
            if Channel::from_topic(topic).is_none() {
                let known: Vec<&str> = Channel::ALL.iter().map(|c| c.topic()).collect();
                return Err(bad(
                    &key,
                    format!("not a topic of the stack (known: {})", known.join(", ")),
                ));
            }
            if !(hz.is_finite() && *hz > 0.0 && *hz <= MAX_RATE_HZ) {
                return Err(bad(
                    &key,
                    format!("{hz} messages/s is outside (0, {MAX_RATE_HZ}]"),
                ));
            }
        }
        Ok(())
    }

    /// The cap of each channel, indexed by [`Channel::index`] (None: every message).
    pub fn caps(&self) -> [Option<f64>; Channel::ALL.len()] {
        let mut caps = [None; Channel::ALL.len()];
        for (topic, hz) in &self.rate_hz {
            if let Some(c) = Channel::from_topic(topic) {
                caps[c.index()] = Some(*hz);
            }
        }
        caps
    }

    /// Reads a parsed table, validated; the error names the first bad key.
    pub fn from_table(table: &toml::Table) -> Result<ViewTable, ViewTableError> {
        // Each key alone over the defaults first, so that a refusal names its key.
        for (key, value) in table {
            let alone = toml::Table::from_iter([(key.clone(), value.clone())]);
            if let Err(e) = toml::Value::Table(alone).try_into::<ViewTable>() {
                return Err(ViewTableError::Key {
                    key: key.clone(),
                    reason: e.message().trim().to_owned(),
                });
            }
        }
        let parsed: ViewTable =
            toml::Value::Table(table.clone())
                .try_into()
                .map_err(|e: toml::de::Error| ViewTableError::Key {
                    key: String::new(),
                    reason: e.message().trim().to_owned(),
                })?;
        parsed.validate()?;
        Ok(parsed)
    }

    /// Parses and validates TOML text holding the table's keys (`origin` names it in errors).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<ViewTable, ViewTableError> {
        let table: toml::Table = toml::from_str(text).map_err(|e| ViewTableError::Toml {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        ViewTable::from_table(&table)
    }

    /// Reads, parses and validates a file holding the table's keys.
    pub fn load(path: &Path) -> Result<ViewTable, ViewTableError> {
        let text = std::fs::read_to_string(path).map_err(|source| ViewTableError::Read {
            path: path.to_owned(),
            source,
        })?;
        ViewTable::from_toml_str(&text, &path.display().to_string())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    #[test]
    fn a_bad_table_is_refused_naming_the_key() {
        let refused = |text: &str| ViewTable::from_toml_str(text, "t").unwrap_err().to_string();
        assert!(refused("bind = \"everywhere\"\n").starts_with("view.bind: "));
        assert!(refused("port = 70000\n").starts_with("view.port: "));
        assert!(refused("client_queue = 0\n").starts_with("view.client_queue: "));
        assert!(refused("queue = 3\n").starts_with("view.queue: unknown field"));
        assert!(refused("[rate_hz]\n\"/tf\" = 0\n").starts_with("view.rate_hz./tf: "));
        assert!(refused("[rate_hz]\n\"/tf\" = \"fast\"\n").starts_with("view.rate_hz: "));
    }

    #[test]
    fn the_defaults_bind_this_host_on_foxglove_s_port() {
        let t = ViewTable::from_toml_str("", "t").unwrap();
        assert_eq!(t, ViewTable::default());
        assert_eq!((t.bind.as_str(), t.port), ("127.0.0.1", 8765));
        assert!(t.caps().iter().all(Option::is_none));
    }
}
