//! `onav top` in a real terminal: tmux runs it in an 80 x 24 window against a running `onav run`
//! (the sim lab), the test reads the rates, the mode and the processes off the screen, presses
//! `q`, and the program ends with exit code 0 and the terminal restored (its alternate screen
//! left, the shell's own screen back).

mod common;

use common::*;
use onav_proc::{Output, Process, Spec};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A tmux server of this test's own (its own socket), killed when dropped.
struct Tmux {
    socket: PathBuf,
}

impl Tmux {
    fn run(&self, args: &[&str]) -> String {
        let out = std::process::Command::new("tmux")
            .arg("-S")
            .arg(&self.socket)
            .args(args)
            .output()
            .expect("tmux");
        assert!(
            out.status.success(),
            "tmux {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// The pane's screen as text.
    fn screen(&self) -> String {
        self.run(&["capture-pane", "-p", "-t", "top"])
    }

    /// Looks at the screen every 100 ms (a terminal says nothing when it changes) until `done`
    /// holds, up to `limit`; the last screen either way.
    fn wait_screen(&self, limit: Duration, mut done: impl FnMut(&str) -> bool) -> (bool, String) {
        let end = Instant::now() + limit;
        loop {
            let screen = self.screen();
            if done(&screen) {
                return (true, screen);
            }
            if Instant::now() > end {
                return (false, screen);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = std::process::Command::new("tmux")
            .arg("-S")
            .arg(&self.socket)
            .arg("kill-server")
            .output();
    }
}

/// The words of a screen line, the box's borders taken out.
fn words(line: &str) -> Vec<String> {
    line.replace(['│', '┌', '┐', '└', '┘', '─'], " ")
        .split_whitespace()
        .map(str::to_owned)
        .collect()
}

/// The rate shown for `topic` (the number after it on its row).
fn rate_of(screen: &str, topic: &str) -> Option<f64> {
    let line = screen.lines().find(|l| l.contains(topic))?;
    let words = words(line);
    let mut words = words.iter().skip_while(|w| *w != topic);
    words.next()?;
    words.next()?.parse().ok()
}

/// Whether a process row shows `name` in `state`.
fn process_in(screen: &str, name: &str, state: &str) -> bool {
    screen
        .lines()
        .any(|l| words(l).windows(2).any(|p| p == [name, state]))
}

fn shell_quote(p: &Path) -> String {
    format!("'{}'", p.to_string_lossy().replace('\'', "'\\''"))
}

#[test]
fn onav_top_shows_the_rates_the_mode_and_the_processes_in_80_by_24_and_quits_on_q() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("toptty");
    let dir = tempfile::tempdir().expect("tempdir");
    // The stack stays up a while after the goal, so the screen can be read at leisure.
    let cfg = sim_stack(
        dir.path(),
        "sim.toml",
        free_udp_port(),
        &[("stop_after_arrival_s = 1.0", "stop_after_arrival_s = 5.0")],
    );
    let out = dir.path().join("trials");
    let spec = Spec::new("onav", bin("onav"))
        .arg("run")
        .arg(&cfg)
        .args(["--duration", "30", "--out"])
        .arg(&out)
        .env("ONAV_IOX_PREFIX", prefix.as_str())
        .stdout(Output::keep())
        .stderr(Output::keep());
    let mut stack = Process::spawn(&spec).expect("onav run");
    stack
        .wait_stdout_line(Duration::from_secs(60), |l| l.contains("sim ready"))
        .unwrap_or_else(|| panic!("the stack did not start:\n{}", stack.stderr().text()));

    let tmux = Tmux {
        socket: dir.path().join("tmux.sock"),
    };
    let command = format!(
        "{} top --prefix {}; echo \"onav top exited $?\"; exec sleep 120",
        shell_quote(&bin("onav")),
        prefix.as_str()
    );
    tmux.run(&[
        "new-session",
        "-d",
        "-s",
        "top",
        "-x",
        "80",
        "-y",
        "24",
        &command,
    ]);
    let (seen, screen) = tmux.wait_screen(Duration::from_secs(30), |s| {
        rate_of(s, "/onav/mocap/frames").is_some_and(|r| r > 50.0)
            && rate_of(s, "/onav/control/timing").is_some_and(|r| r > 50.0)
            && s.contains("mode run")
            && process_in(s, "loop", "running")
    });
    assert!(seen, "onav top did not show the running stack:\n{screen}");
    eprintln!("onav top, 80 x 24:\n{screen}");
    for want in [
        "lateness over 10 s",
        "p99",
        "overruns",
        "watchdog ok",
        "focal",
    ] {
        assert!(screen.contains(want), "{want:?} missing:\n{screen}");
    }
    assert!(
        screen.lines().count() <= 24 && screen.lines().all(|l| l.chars().count() <= 80),
        "{screen}"
    );
    // The screen with its escapes, for the README's picture:
    // `python3 scripts/ansi_to_png.py target/tmp/onav-top.ansi docs/figures/onav-top.png`.
    let styled = tmux.run(&["capture-pane", "-p", "-e", "-t", "top"]);
    let _ = std::fs::write(
        Path::new(env!("CARGO_TARGET_TMPDIR")).join("onav-top.ansi"),
        styled,
    );

    tmux.run(&["send-keys", "-t", "top", "q"]);
    let (quit, screen) =
        tmux.wait_screen(Duration::from_secs(10), |s| s.contains("onav top exited"));
    assert!(quit, "q did not end onav top:\n{screen}");
    assert!(screen.contains("onav top exited 0"), "{screen}");
    assert!(
        !screen.contains("/onav/mocap/frames"),
        "the terminal was not restored (the monitor's screen is still up):\n{screen}"
    );

    let status = stack
        .wait_exit(Duration::from_secs(90))
        .unwrap_or_else(|e| panic!("onav run did not end: {e}"));
    assert!(
        status.success(),
        "onav run: {status}\n{}",
        stack.stderr().text()
    );
}
