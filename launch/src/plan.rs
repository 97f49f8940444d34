//! The plan of a run: the stack's processes in start order with their arguments, and the
//! process tables the launcher writes for them into the run folder.
//!
//! Start order: the logger first (it records everything), the live viewer (it only reads, and
//! sees the trial from its start), the loop, the drive (so the robot hears the first commands),
//! then the mocap sources (ingest, the sim; or replay alone when the stack has a `[replay]`
//! table). Stop order ([`STOP_ORDER`]): the loop first (it commands zero and publishes its
//! Stop while the logger still records), the mocap sources, the drive (it sends zero as it
//! stops), the viewer, the logger last.

use std::path::{Path, PathBuf};

use crate::config::StackConfig;

/// The order processes are stopped in (`view` for the stacks that have one).
pub const STOP_ORDER: [&str; 7] = ["loop", "ingest", "sim", "replay", "drive", "view", "logger"];

/// How long the logger, asked to stop while a trial file is open, waits for the loop's Stop
/// (which finishes the file) before it finishes the file itself (`onav-logger --await-stop`):
/// when the launcher is killed the kernel signals every child at once (see
/// [`crate::supervise`]), and the loop's zero and Stop must still be in the file.
pub const LOGGER_AWAIT_STOP_S: f64 = 2.0;

/// Whether a process whose exit 0 ends the trial (the stack then stops in order): the loop,
/// and replay, which exits at the end of its file.
pub fn ends_trial(name: &str) -> bool {
    matches!(name, "loop" | "replay")
}

/// One process of the stack.
#[derive(Clone, Debug)]
pub struct ProcessSpec {
    /// Short name used in output (`logger`, `view`, `loop`, `ingest`, `sim`, `drive`).
    pub name: &'static str,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// Restarted when it dies (logger, view, ingest); a dead non-restartable process ends the
    /// run.
    pub restartable: bool,
}

/// A plan that cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// A process table could not be written.
    #[error("writing {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A process table could not be encoded as TOML.
    #[error("encoding a process table: {0}")]
    Encode(#[from] toml::ser::Error),
}

type Result<T> = std::result::Result<T, PlanError>;

/// What the plan depends on besides the stack configuration.
#[derive(Clone, Debug)]
pub struct PlanOptions {
    /// The run folder, where the process tables are written.
    pub run_dir: PathBuf,
    /// The logger's output folder (absolute).
    pub out: PathBuf,
    /// The trial's length, s (the loop ends it).
    pub duration: Option<f64>,
    /// The folder of the stack's executables.
    pub bin_dir: PathBuf,
}

fn write_table(dir: &Path, name: &str, table: &toml::Table) -> Result<PathBuf> {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(table)?).map_err(|source| PlanError::Write {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// The `[logger]` table as onav-logger flags: written to `dir/logger.toml` and passed with
/// `--config-table`; the logger's own table type checks it (a bad key is refused by name).
fn logger_flags(dir: &Path, table: &toml::Table) -> Result<Vec<String>> {
    let path = write_table(dir, "logger", table)?;
    Ok(vec![
        "--config-table".into(),
        path.to_string_lossy().into_owned(),
    ])
}

/// The processes of `stack`, in start order; writes their tables into the run folder.
pub fn plan(stack: &StackConfig, options: &PlanOptions) -> Result<Vec<ProcessSpec>> {
    let exe = |name: &str| options.bin_dir.join(name);
    let path_text = |p: &Path| p.to_string_lossy().into_owned();
    let mut specs: Vec<ProcessSpec> = Vec::new();
    if let Some(table) = &stack.logger {
        let mut args: Vec<String> = vec![
            "--out".into(),
            path_text(&options.out),
            "--name".into(),
            stack.name.clone(),
            "--config".into(),
            path_text(&stack.path),
        ];
        if let Some(scenario) = stack
            .sim
            .as_ref()
            .filter(|_| stack.replay.is_none())
            .and_then(|t| t.get("scenario"))
            .and_then(|v| v.as_str())
        {
            args.push("--scenario".into());
            args.push(scenario.to_string());
        }
        args.extend(logger_flags(&options.run_dir, table)?);
        args.push("--await-stop".into());
        args.push(LOGGER_AWAIT_STOP_S.to_string());
        specs.push(ProcessSpec {
            name: "logger",
            program: exe("onav-logger"),
            args,
            restartable: true,
        });
    }
    if let Some(table) = &stack.view {
        // The viewer's own table type checks it when it starts (a bad key is refused by name).
        let cfg = path_text(&write_table(&options.run_dir, "view", table)?);
        specs.push(ProcessSpec {
            name: "view",
            program: exe("onav-view"),
            args: vec!["--config".into(), cfg],
            restartable: true,
        });
    }
    let loop_cfg = write_table(&options.run_dir, "loop", &stack.loop_table)?;
    let mut loop_args = vec!["--config".into(), path_text(&loop_cfg)];
    if let Some(d) = options.duration {
        loop_args.push("--duration".into());
        loop_args.push(d.to_string());
    }
    specs.push(ProcessSpec {
        name: "loop",
        program: exe("onav-loop"),
        args: loop_args,
        restartable: false,
    });
    // The drive, ingest and the sim (or replay in their place) each get their table as a file
    // of its own.
    let replaying = stack.replay.is_some();
    let tables = [
        ("drive", &stack.drive, "onav-drive", false),
        ("ingest", &stack.ingest, "onav-ingest", true),
        ("sim", &stack.sim, "onav-sim", false),
        ("replay", &stack.replay, "onav-replay", false),
    ];
    for (name, table, program, restartable) in tables {
        let Some(table) = table else { continue };
        if replaying && matches!(name, "ingest" | "sim") {
            continue;
        }
        let cfg = path_text(&write_table(&options.run_dir, name, table)?);
        let args = match name {
            "sim" => vec!["live".into(), cfg],
            "replay" => vec!["play".into(), "--config-table".into(), cfg],
            _ => vec!["--config".into(), cfg],
        };
        specs.push(ProcessSpec {
            name,
            program: exe(program),
            args,
            restartable,
        });
    }
    Ok(specs)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    #[test]
    fn the_plan_starts_the_logger_first_and_hands_each_process_its_table() {
        let dir = tempfile::tempdir().unwrap();
        let stack = StackConfig::parse(
            &dir.path().join("stack.toml"),
            "name = \"t\"\n[logger]\nflush_ms = 50\n[loop]\nrate_hz = 100\n\
             [ingest]\nport = 1\n[sim]\nscenario = \"s.toml\"\n[drive]\nenabled = true\n\
             [view]\nport = 0\n",
        )
        .unwrap();
        let options = PlanOptions {
            run_dir: dir.path().to_path_buf(),
            out: PathBuf::from("/trials"),
            duration: Some(6.0),
            bin_dir: PathBuf::from("/bin-dir"),
        };
        let specs = plan(&stack, &options).unwrap();
        let names: Vec<&str> = specs.iter().map(|s| s.name).collect();
        assert_eq!(names, ["logger", "view", "loop", "drive", "ingest", "sim"]);
        let logger = &specs[0];
        assert_eq!(logger.program, Path::new("/bin-dir/onav-logger"));
        assert!(logger.restartable);
        assert_eq!(&logger.args[..4], ["--out", "/trials", "--name", "t"]);
        assert_eq!(logger.args[6], "--scenario");
        assert_eq!(logger.args[8], "--config-table");
        let logger_table = std::fs::read_to_string(&logger.args[9]).unwrap();
        assert_eq!(logger.args[10..], ["--await-stop", "2"]);
        assert!(logger_table.contains("flush_ms = 50"), "{logger_table}");
        assert_eq!(specs[1].program, Path::new("/bin-dir/onav-view"));
        assert!(specs[1].restartable);
        let view_table = std::fs::read_to_string(&specs[1].args[1]).unwrap();
        assert!(view_table.contains("port = 0"), "{view_table}");
        assert_eq!(specs[2].args[2..], ["--duration", "6"]);
        assert_eq!(specs[5].args[0], "live");
        let loop_table = std::fs::read_to_string(dir.path().join("loop.toml")).unwrap();
        assert!(loop_table.contains("rate_hz = 100"), "{loop_table}");
        for name in ["view", "drive", "ingest", "sim"] {
            assert!(dir.path().join(format!("{name}.toml")).exists(), "{name}");
        }
        // Every process the plan starts has a place in the stop order.
        assert!(names.iter().all(|n| STOP_ORDER.contains(n)));
    }

    #[test]
    fn the_logger_table_is_handed_over_as_written_for_the_logger_to_judge() {
        // The logger's own table type refuses an unknown key by name when it starts (see
        // tests/bad_config.rs); the plan passes the table through unchanged.
        let dir = tempfile::tempdir().unwrap();
        let stack = StackConfig::parse(
            &dir.path().join("stack.toml"),
            "name = \"t\"\n[logger]\nflush = 50\n[loop]\n[sim]\n",
        )
        .unwrap();
        let options = PlanOptions {
            run_dir: dir.path().to_path_buf(),
            out: PathBuf::from("/trials"),
            duration: None,
            bin_dir: PathBuf::from("/bin-dir"),
        };
        let specs = plan(&stack, &options).unwrap();
        let table = std::fs::read_to_string(dir.path().join("logger.toml")).unwrap();
        assert_eq!(table.trim(), "flush = 50");
        let at = specs[0]
            .args
            .iter()
            .position(|a| a == "--config-table")
            .unwrap();
        assert_eq!(
            specs[0].args.get(at + 1).map(String::as_str),
            dir.path().join("logger.toml").to_str()
        );
    }

    #[test]
    fn a_replay_table_starts_replay_in_place_of_ingest_and_the_sim() {
        let dir = tempfile::tempdir().unwrap();
        let stack = StackConfig::parse(
            &dir.path().join("stack.toml"),
            "name = \"t\"\n[logger]\n[loop]\nrate_hz = 100\n[ingest]\nport = 1\n\
             [sim]\nscenario = \"s.toml\"\n[replay]\nfile = \"t.mcap\"\nspeed = 2.0\n",
        )
        .unwrap();
        let options = PlanOptions {
            run_dir: dir.path().to_path_buf(),
            out: PathBuf::from("/trials"),
            duration: None,
            bin_dir: PathBuf::from("/bin-dir"),
        };
        let specs = plan(&stack, &options).unwrap();
        let names: Vec<&str> = specs.iter().map(|s| s.name).collect();
        assert_eq!(names, ["logger", "loop", "replay"]);
        let replay = &specs[2];
        assert_eq!(replay.program, Path::new("/bin-dir/onav-replay"));
        assert_eq!(replay.args[..2], ["play", "--config-table"]);
        assert!(!replay.restartable);
        let table = std::fs::read_to_string(&replay.args[2]).unwrap();
        assert!(table.contains("speed = 2.0"), "{table}");
        assert!(!specs[0].args.contains(&"--scenario".to_string()));
        assert!(names.iter().all(|n| STOP_ORDER.contains(n)));
        assert!(ends_trial("replay") && ends_trial("loop") && !ends_trial("ingest"));
    }
}
