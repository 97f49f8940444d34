//! A child's piped stream, read line by line on a thread of its own: forwarded whole, kept, and
//! waited on.

use std::io::{BufRead, BufReader, Read, Write};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use crate::spec::Forward;

/// The lines of one piped stream of a child (see [`crate::Output::Lines`]).
///
/// Lines are counted from 0 in the order the child wrote them; the waits take the index to
/// look from, so a caller can wait for "the next line like this" or "any line like this".
#[derive(Debug)]
pub struct Lines {
    state: Mutex<State>,
    changed: Condvar,
}

#[derive(Debug, Default)]
struct State {
    /// Every line, when kept.
    kept: Vec<String>,
    /// Whether lines are kept.
    keep: bool,
    /// `READY` was seen (stdout only).
    ready: bool,
    /// The pipe reached its end (the child, and whatever inherited the pipe, closed it).
    closed: bool,
}

/// What [`Lines::wait_ready_until`] saw.
pub(crate) enum ReadyWait {
    Ready,
    Closed,
    TimedOut,
}

impl Lines {
    fn new(keep: bool) -> Lines {
        Lines {
            state: Mutex::new(State {
                keep,
                ..State::default()
            }),
            changed: Condvar::new(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Every kept line so far (empty when the stream's lines are not kept).
    pub fn all(&self) -> Vec<String> {
        self.lock().kept.clone()
    }

    /// Every kept line so far, joined with newlines.
    pub fn text(&self) -> String {
        self.lock().kept.join("\n")
    }

    /// How many lines are kept so far (the index the next line will have).
    pub fn len(&self) -> usize {
        self.lock().kept.len()
    }

    /// Whether no line is kept yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether the stream reached its end (no line will come any more).
    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Waits until `look` finds something in the state (returned) or `deadline` passes
    /// (`None`); `look` sees the state at once and after every change.
    fn wait_until<R>(
        &self,
        deadline: Instant,
        mut look: impl FnMut(&State) -> Option<R>,
    ) -> Option<R> {
        let mut state = self.lock();
        loop {
            if let Some(found) = look(&state) {
                return Some(found);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            state = self
                .changed
                .wait_timeout(state, left)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
    }

    /// The first kept line at index `from` or later that satisfies `pred`, with its index,
    /// waiting up to `timeout` for it; `None` when it did not come in time or the stream ended
    /// without it.
    pub fn wait_for(
        &self,
        from: usize,
        timeout: Duration,
        mut pred: impl FnMut(&str) -> bool,
    ) -> Option<(usize, String)> {
        let mut next = from;
        let found = self.wait_until(Instant::now() + timeout, |state| {
            while next < state.kept.len() {
                if pred(&state.kept[next]) {
                    return Some(Some((next, state.kept[next].clone())));
                }
                next += 1;
            }
            state.closed.then_some(None)
        });
        found.flatten()
    }

    /// The next kept line after `*cursor` that satisfies `pred` (lines before it are passed
    /// over); moves the cursor past it. `None` as [`Lines::wait_for`].
    pub fn wait_next(
        &self,
        cursor: &mut usize,
        timeout: Duration,
        pred: impl FnMut(&str) -> bool,
    ) -> Option<String> {
        let (at, line) = self.wait_for(*cursor, timeout, pred)?;
        *cursor = at + 1;
        Some(line)
    }

    /// Waits up to `timeout` for the end of the stream; whether it came.
    pub fn wait_closed(&self, timeout: Duration) -> bool {
        self.wait_until(Instant::now() + timeout, |state| state.closed.then_some(()))
            .is_some()
    }

    /// Waits until READY was seen, the stream ended, or `deadline`.
    pub(crate) fn wait_ready_until(&self, deadline: Instant) -> ReadyWait {
        self.wait_until(deadline, |state| {
            if state.ready {
                Some(ReadyWait::Ready)
            } else {
                state.closed.then_some(ReadyWait::Closed)
            }
        })
        .unwrap_or(ReadyWait::TimedOut)
    }

    fn push(&self, line: String, is_ready: bool) {
        let mut state = self.lock();
        state.ready |= is_ready;
        if state.keep {
            state.kept.push(line);
        }
        drop(state);
        self.changed.notify_all();
    }

    fn close(&self) {
        self.lock().closed = true;
        self.changed.notify_all();
    }
}

/// Starts the thread that reads `pipe` to its end: each line forwarded whole as
/// `[name] line` to `forward`, kept when `keep`, READY noted when `watch_ready`.
pub(crate) fn read_lines(
    name: &str,
    pipe: impl Read + Send + 'static,
    forward: Option<Forward>,
    keep: bool,
    watch_ready: bool,
) -> std::io::Result<Arc<Lines>> {
    let lines = Arc::new(Lines::new(keep));
    let shared = Arc::clone(&lines);
    let tag = format!("[{name}] ");
    std::thread::Builder::new()
        .name(format!("{name}-output"))
        .spawn(move || {
            let mut reader = BufReader::new(pipe);
            let mut raw = Vec::new();
            let mut out = Vec::new();
            loop {
                raw.clear();
                match reader.read_until(b'\n', &mut raw) {
                    Ok(0) => break,
                    Ok(_) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(_) => break,
                }
                let body = raw.strip_suffix(b"\n").unwrap_or(&raw);
                let body = body.strip_suffix(b"\r").unwrap_or(body);
                let line = String::from_utf8_lossy(body).into_owned();
                if let Some(to) = forward {
                    out.clear();
                    out.extend_from_slice(tag.as_bytes());
                    out.extend_from_slice(line.as_bytes());
                    out.push(b'\n');
                    // A closed stream of ours does not stop the draining.
                    let _ = write_whole(to, &out);
                }
                let is_ready = watch_ready && line.trim() == "READY";
                shared.push(line, is_ready);
            }
            shared.close();
        })?;
    Ok(lines)
}

/// Held while a whole line is written to this process's stdout or stderr: one lock for both,
/// so a line is never spliced with another, not even when stdout and stderr are one pipe or
/// one terminal (as under systemd, or `2>&1`) and a line is longer than the pipe takes at once.
static FORWARDING: Mutex<()> = Mutex::new(());

/// Writes `bytes` (whole lines) to `to` under [`FORWARDING`] and the stream's own lock, flushed.
fn write_whole(to: Forward, bytes: &[u8]) -> std::io::Result<()> {
    let _whole = FORWARDING.lock().unwrap_or_else(PoisonError::into_inner);
    fn put(w: &mut impl Write, bytes: &[u8]) -> std::io::Result<()> {
        w.write_all(bytes)?;
        w.flush()
    }
    match to {
        Forward::Stdout => put(&mut std::io::stdout().lock(), bytes),
        Forward::Stderr => put(&mut std::io::stderr().lock(), bytes),
    }
}

/// Writes `line` and a newline to this process's stdout or stderr as one whole line, under the
/// lock the forwarded lines of the children are written under (so the starter's own lines are
/// never spliced with theirs either). A failed write (a closed pipe, a hung-up terminal) is
/// returned, never a panic, unlike `println!`.
pub fn write_line(to: Forward, line: &str) -> std::io::Result<()> {
    let mut bytes = Vec::with_capacity(line.len() + 1);
    bytes.extend_from_slice(line.as_bytes());
    bytes.push(b'\n');
    write_whole(to, &bytes)
}

/// The lines of a stream that is not read line by line (never any).
pub(crate) fn unread() -> Arc<Lines> {
    let lines = Lines::new(false);
    lines.lock().closed = true;
    Arc::new(lines)
}
