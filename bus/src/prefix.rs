//! The files iceoryx2 keeps for a prefix, and their removal by whoever made the prefix.
//!
//! Every node, service and port of a run lives in files named after the run's prefix (see
//! [`crate::ipc`] and [`crate::ipc::PREFIX_ENV`]): in `/dev/shm` (the data segments and
//! management blocks) and under `/tmp/iceoryx2` (node, service and port records, one and two
//! folders down). iceoryx2 removes most of them when the last port closes, but not all (the
//! node id counter, the records of a process that was killed), so a test or a tool that makes a
//! prefix for itself removes what is left once it is done: [`OwnedPrefix`] does it when dropped,
//! a panic included. A real stack's files (the default prefix [`crate::ipc::DEFAULT_PREFIX`],
//! `onav_`, or the operator's) are never touched: [`unique_prefix`] never starts with it.
//!
//! ```
//! use onav_bus::prefix::OwnedPrefix;
//! let prefix = OwnedPrefix::unique("doc");
//! assert!(prefix.as_str().starts_with("onavt"));
//! {
//!     let bus = onav_bus::Bus::open_with_prefix("doc", prefix.as_str())?;
//!     let _publisher = bus.cmd_publisher()?;
//! }
//! drop(prefix); // every file of the prefix goes with it
//! # Ok::<(), onav_bus::BusError>(())
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// Where iceoryx2 keeps files, and how many folders down it keeps them.
const ROOTS: [(&str, u32); 2] = [("/dev/shm", 0), ("/tmp/iceoryx2", 2)];

/// A prefix no other process of the host uses: `onavt<pid>_<tag>_<n>_` (the tag's letters and
/// digits, at most 16; `n` counts the calls of this process), never the default `onav_`.
pub fn unique_prefix(tag: &str) -> String {
    static CALLS: AtomicU32 = AtomicU32::new(0);
    let tag: String = tag
        .chars()
        .filter(char::is_ascii_alphanumeric)
        .take(16)
        .collect();
    format!(
        "onavt{}_{tag}_{}_",
        std::process::id(),
        CALLS.fetch_add(1, Ordering::Relaxed)
    )
}

/// Whether a file name belongs to `prefix`.
fn belongs(name: &str, prefix: &str) -> bool {
    name.strip_prefix("iox2_")
        .unwrap_or(name)
        .starts_with(prefix)
}

/// Every file (or folder) iceoryx2 keeps for `prefix` right now.
pub fn prefix_files(prefix: &str) -> Vec<PathBuf> {
    fn walk(dir: &Path, prefix: &str, depth: u32, found: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path();
            if belongs(&e.file_name().to_string_lossy(), prefix) {
                found.push(path);
            } else if depth > 0 && path.is_dir() {
                walk(&path, prefix, depth - 1, found);
            }
        }
    }
    let mut found = Vec::new();
    for (root, depth) in ROOTS {
        walk(Path::new(root), prefix, depth, &mut found);
    }
    found.sort();
    found
}

/// Removes every file iceoryx2 keeps for `prefix` (and a record folder that is left empty by
/// it); returns how many went. Only for a prefix this process made for itself, once every port
/// under it is closed.
pub fn remove_prefix_files(prefix: &str) -> usize {
    let mut removed = 0;
    let mut folders: Vec<PathBuf> = Vec::new();
    for path in prefix_files(prefix) {
        let gone = std::fs::remove_file(&path)
            .or_else(|_| std::fs::remove_dir_all(&path))
            .is_ok();
        if gone {
            removed += 1;
            // A node's record folder (/tmp/iceoryx2/nodes/<id>/) emptied of our records goes
            // too; a folder still holding another prefix's records stays (remove_dir refuses).
            if let Some(parent) = path.parent() {
                let top = ROOTS.iter().any(|(root, _)| Path::new(root) == parent)
                    || ROOTS
                        .iter()
                        .any(|(root, _)| parent.parent() == Some(Path::new(root)));
                if !top && !folders.iter().any(|f| f == parent) {
                    folders.push(parent.to_path_buf());
                }
            }
        }
    }
    for folder in folders {
        let _ = std::fs::remove_dir(folder);
    }
    removed
}

/// A prefix this process made for itself: its iceoryx2 files are removed when it is dropped
/// (a panic included). Declare it before the buses and processes that use it, so it is dropped
/// after them.
#[derive(Debug)]
pub struct OwnedPrefix(String);

impl OwnedPrefix {
    /// A new [`unique_prefix`] for `tag`.
    pub fn unique(tag: &str) -> OwnedPrefix {
        OwnedPrefix(unique_prefix(tag))
    }

    /// Takes ownership of `prefix` (made by this process, e.g. from [`unique_prefix`]).
    pub fn new(prefix: impl Into<String>) -> OwnedPrefix {
        OwnedPrefix(prefix.into())
    }

    /// The prefix.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The files iceoryx2 keeps for it right now.
    pub fn files(&self) -> Vec<PathBuf> {
        prefix_files(&self.0)
    }
}

impl std::ops::Deref for OwnedPrefix {
    type Target = str;

    fn deref(&self) -> &str {
        &self.0
    }
}

impl Drop for OwnedPrefix {
    fn drop(&mut self) {
        remove_prefix_files(&self.0);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    #[test]
    fn unique_prefixes_differ_and_never_are_the_default_or_a_start_of_another() {
        let a = unique_prefix("load");
        let b = unique_prefix("load");
        let c = unique_prefix("load1");
        assert_ne!(a, b);
        for p in [&a, &b, &c] {
            assert!(!p.starts_with(crate::ipc::DEFAULT_PREFIX), "{p}");
            assert!(p.ends_with('_'));
        }
        for (x, y) in [(&a, &b), (&b, &a), (&a, &c), (&c, &a), (&b, &c), (&c, &b)] {
            assert!(!y.starts_with(x.as_str()), "{x} starts {y}");
        }
        assert!(!belongs("onav_abc.data", &a));
        assert!(belongs(&format!("iox2_{a}x.node"), &a));
    }

    #[test]
    fn an_owned_prefix_removes_every_file_of_its_bus_when_dropped() {
        let prefix = OwnedPrefix::unique("drop");
        {
            let bus = crate::Bus::open_with_prefix("prefix-test", prefix.as_str()).unwrap();
            let mut publisher = bus.cmd_publisher().unwrap();
            let _subscriber = bus.cmd_subscriber().unwrap();
            publisher
                .publish(&mut crate::DriveCommand::default())
                .unwrap();
            assert!(!prefix.files().is_empty(), "the bus made no file");
        }
        let name = prefix.as_str().to_owned();
        drop(prefix);
        assert_eq!(prefix_files(&name), Vec::<PathBuf>::new());
    }
}
