//! `onav top`: a terminal monitor of a running stack, attached by its iceoryx2 prefix. It only
//! reads the bus (its subscribers are ordinary ones: a monitor that falls behind loses its own
//! oldest samples, counted, and never slows a publisher), and shows a few times a second, in
//! 80 x 24 (it works over ssh):
//!
//! - per channel: the rate, the messages received, the seq gaps its own subscriber saw, and the
//!   frames the loop lost;
//! - the loop's wake-up lateness p50, p99 and max over the last 10 s (from `TickTiming`) and its
//!   overrun count;
//! - the mode, the watchdog's state, z, u and the focal human;
//! - the processes' health as the launcher sees it (`ProcessHealth` on `onav/launch/health`).
//!
//! `q`, Esc or Ctrl-C quits and restores the terminal (so does SIGINT/SIGTERM, via the stop
//! flag, and a panic).
//!
//! - [`model`]: the subscribers and the figures ([`model::Monitor`], [`model::Snapshot`]).
//! - [`ui`]: one screen.

pub mod model;
pub mod ui;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};

/// What the terminal has for us.
enum Input {
    /// Nothing within the wait.
    None,
    /// Bytes to read.
    Ready,
    /// The terminal is gone (hang-up, error, or the end of input).
    HungUp,
}

/// Waits up to `timeout` for input on stdin (the terminal).
fn wait_for_input(timeout: Duration) -> Input {
    let mut fd = libc::pollfd {
        fd: libc::STDIN_FILENO,
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
    // SAFETY: poll(2) on one pollfd that lives on this stack frame for the call.
    let n = unsafe { libc::poll(&mut fd, 1, ms) };
    if n < 0 {
        // EINTR (a signal: the stop flag is looked at next) or a real error: no input now.
        return Input::None;
    }
    if fd.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
        return Input::HungUp;
    }
    if fd.revents & libc::POLLIN != 0 {
        Input::Ready
    } else {
        Input::None
    }
}

/// How often the bus is drained between two screens.
const DRAIN: Duration = Duration::from_millis(50);

/// `onav top` failed.
#[derive(Debug, thiserror::Error)]
pub enum TopError {
    /// The bus could not be opened.
    #[error("bus: {0}")]
    Bus(#[from] onav_bus::BusError),
    /// The terminal failed.
    #[error("terminal: {0}")]
    Terminal(#[from] std::io::Error),
}

/// Runs the monitor on the stack under `prefix` in this terminal, a new screen every
/// `refresh`, until `q`, Esc, Ctrl-C or `stop`.
pub fn run(prefix: &str, refresh: Duration, stop: &AtomicBool) -> Result<(), TopError> {
    let mut monitor = model::Monitor::open(prefix)?;
    // Raw mode, the alternate screen, and a panic hook that restores the terminal.
    let mut terminal = ratatui::init();
    let result = watch(&mut terminal, &mut monitor, refresh, stop);
    ratatui::restore();
    result
}

fn watch(
    terminal: &mut ratatui::DefaultTerminal,
    monitor: &mut model::Monitor,
    refresh: Duration,
    stop: &AtomicBool,
) -> Result<(), TopError> {
    let mut next_screen = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        monitor.poll()?;
        if Instant::now() >= next_screen {
            let snap = monitor.snapshot(onav_bus::monotonic_ns());
            terminal.draw(|f| ui::render(f, &snap))?;
            next_screen = Instant::now() + refresh;
        }
        // Keys, or the next drain of the bus, whichever comes first. The terminal is watched
        // with poll(2) first: when it hangs up (the ssh session or the tmux pane is gone),
        // crossterm's own poll would spin on the end of input and never return.
        match wait_for_input(DRAIN) {
            Input::HungUp => break,
            Input::None => continue,
            Input::Ready => {}
        }
        if event::poll(Duration::ZERO)? {
            if let Event::Key(key) = event::read()? {
                let ctrl_c =
                    key.code == KeyCode::Char('c') && key.modifiers.contains(KeyModifiers::CONTROL);
                if key.kind == KeyEventKind::Press
                    && (ctrl_c || matches!(key.code, KeyCode::Char('q') | KeyCode::Esc))
                {
                    break;
                }
            }
        }
    }
    Ok(())
}
