//! The processes' health as the launcher sees it, published on the bus for monitors (`onav
//! top`): one [`ProcessHealth`] on `onav/launch/health` with every process of the plan (state,
//! pid, restarts, last exit code, since when), published when something changed and at least
//! every second.
//!
//! The board never stops a run: if the bus cannot be opened (another user's iceoryx2 files, a
//! full `/dev/shm`), the launcher runs without it and says so once.

use std::time::{Duration, Instant};

use onav_bus::MAX_PROCESSES;
use onav_bus::{monotonic_ns, Bus, ProcessEntry, ProcessHealth, ProcessState, Publisher};

/// The longest the board stays silent.
pub const REPUBLISH: Duration = Duration::from_secs(1);

/// The health of the plan's processes, and its publisher.
pub struct HealthBoard {
    publisher: Option<(Bus, Publisher<ProcessHealth>)>,
    health: ProcessHealth,
    changed: bool,
    last: Option<Instant>,
}

impl HealthBoard {
    /// A board of `names` (in start order, at most [`MAX_PROCESSES`]), all waiting, on the bus
    /// of this run's prefix; `Err` carries why there is no publisher (the board still works).
    pub fn open(names: &[&str]) -> (HealthBoard, Option<String>) {
        let mut health = ProcessHealth {
            launcher_pid: std::process::id(),
            ..ProcessHealth::EMPTY
        };
        for (slot, name) in health
            .processes
            .iter_mut()
            .zip(names.iter().take(MAX_PROCESSES))
        {
            slot.set_name(name);
            slot.since_ns = monotonic_ns();
        }
        health.process_count = names.len().min(MAX_PROCESSES) as u32;
        let (publisher, problem) = match Bus::open("onav-launcher").and_then(|bus| {
            let publisher = bus.health_publisher()?;
            Ok((bus, publisher))
        }) {
            Ok(p) => (Some(p), None),
            Err(e) => (None, Some(e.to_string())),
        };
        let board = HealthBoard {
            publisher,
            health,
            changed: true,
            last: None,
        };
        (board, problem)
    }

    /// The board as it stands.
    pub fn health(&self) -> &ProcessHealth {
        &self.health
    }

    fn entry(&mut self, name: &str) -> Option<&mut ProcessEntry> {
        let n = self.health.process_count as usize;
        self.health.processes[..n]
            .iter_mut()
            .find(|e| e.name() == name)
    }

    /// `name` entered `state` (pid 0 when not running; `exit_code` of its end, if it ended).
    pub fn set(&mut self, name: &str, state: ProcessState, pid: u32, exit_code: Option<i32>) {
        let Some(entry) = self.entry(name) else {
            return;
        };
        let code = state as u32;
        if entry.state != code {
            entry.since_ns = monotonic_ns();
        }
        let changed = entry.state != code
            || entry.pid != pid
            || exit_code.is_some_and(|c| c != entry.exit_code);
        entry.state = code;
        entry.pid = pid;
        if let Some(c) = exit_code {
            entry.exit_code = c;
        }
        self.changed |= changed;
    }

    /// `name` was restarted once more.
    pub fn restarted(&mut self, name: &str) {
        if let Some(entry) = self.entry(name) {
            entry.restarts += 1;
            self.changed = true;
        }
    }

    /// Publishes when something changed or [`REPUBLISH`] passed since the last time.
    pub fn publish_due(&mut self) {
        let due = self.changed || self.last.is_none_or(|t| t.elapsed() >= REPUBLISH);
        if !due {
            return;
        }
        if let Some((_, publisher)) = self.publisher.as_mut() {
            // A failed publish is not worth ending a trial for; the next one tries again.
            let _ = publisher.publish(&mut self.health);
        }
        self.changed = false;
        self.last = Some(Instant::now());
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    #[test]
    fn the_board_follows_each_process_and_counts_restarts() {
        // The board alone, with no publisher (tests/top_tty.rs reads the published board).
        let mut board = HealthBoard {
            publisher: None,
            health: ProcessHealth::EMPTY,
            changed: false,
            last: None,
        };
        board.health.process_count = 2;
        board.health.processes[0].set_name("logger");
        board.health.processes[1].set_name("loop");
        board.set("loop", ProcessState::Running, 42, None);
        assert!(board.changed);
        board.publish_due();
        assert!(!board.changed);
        board.set("loop", ProcessState::Running, 42, None);
        assert!(!board.changed, "nothing changed");
        board.set("logger", ProcessState::Restarting, 0, Some(-1));
        board.restarted("logger");
        let logger = board.health().processes()[0];
        assert_eq!(logger.process_state(), Ok(ProcessState::Restarting));
        assert_eq!(logger.restarts, 1);
        board.set("nobody", ProcessState::Failed, 0, None);
        assert_eq!(board.health().processes().len(), 2);
    }
}
