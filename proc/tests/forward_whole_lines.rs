//! Two children writing long lines fast, forwarded by a starter whose stdout and stderr are one
//! pipe (as under systemd, or `2>&1`): every forwarded line arrives whole, `[name] ` and its
//! line, never spliced with another child's or with the starter's own lines.
#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use onav_proc::{write_line, Forward, Output, Process, Spec};

/// Set in the re-executed test binary: it is then the starter.
const STARTER_ENV: &str = "ONAV_PROC_TEST_STARTER";
const LINE_LEN: usize = 100_000;
const LINES: usize = 40;

/// A shell writing `LINES` lines of `LINE_LEN` times `letter` to its stdout or stderr; the
/// shell's `printf` writes such a line in several pieces, so the starter reads partial lines.
fn writer(letter: char, to_stderr: bool) -> String {
    let redirect = if to_stderr { " >&2" } else { "" };
    format!(
        "s=$(head -c {LINE_LEN} /dev/zero | tr '\\0' {letter}); i=0; \
         while [ $i -lt {LINES} ]; do printf '%s\\n' \"$s\"{redirect}; i=$((i+1)); done"
    )
}

/// The starter: three children at once (two forwarded to stdout, one to stderr) and lines of
/// its own on both streams while they write.
fn starter() {
    // The test harness has written "test NAME ... " without a newline: end that line first.
    write_line(Forward::Stdout, "").unwrap();
    let spawn = |name: &str, letter: char, to_stderr: bool| {
        let out = Output::forward(if to_stderr {
            Forward::Stderr
        } else {
            Forward::Stdout
        });
        let spec = Spec::new(name, "/bin/sh").args(["-c", &writer(letter, to_stderr)]);
        let spec = if to_stderr {
            spec.stderr(out)
        } else {
            spec.stdout(out)
        };
        Process::spawn(&spec).unwrap()
    };
    let mut children = [
        spawn("a", 'a', false),
        spawn("b", 'b', false),
        spawn("c", 'c', true),
    ];
    let own = "s".repeat(LINE_LEN);
    for i in 0..LINES {
        let to = if i % 2 == 0 {
            Forward::Stdout
        } else {
            Forward::Stderr
        };
        write_line(to, &format!("[starter] {own}")).unwrap();
    }
    for child in &mut children {
        assert!(child.wait_exit(Duration::from_secs(60)).unwrap().success());
    }
}

#[test]
fn forwarded_lines_arrive_whole_even_on_one_pipe_for_stdout_and_stderr() {
    if std::env::var_os(STARTER_ENV).is_some() {
        starter();
        return;
    }
    let (mut reader, writer) = std::io::pipe().unwrap();
    let mut starter = Command::new(std::env::current_exe().unwrap())
        .args([
            "forwarded_lines_arrive_whole_even_on_one_pipe_for_stdout_and_stderr",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(STARTER_ENV, "1")
        .stdin(Stdio::null())
        .stdout(Stdio::from(writer.try_clone().unwrap()))
        .stderr(Stdio::from(writer))
        .spawn()
        .unwrap();
    // The pipe ends when the starter and its children are gone (bounded below).
    let reading = std::thread::spawn(move || {
        let mut all = Vec::new();
        reader.read_to_end(&mut all).unwrap();
        all
    });
    let end = Instant::now() + Duration::from_secs(120);
    let status = loop {
        if let Some(status) = starter.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > end {
            let _ = starter.kill();
            panic!("the starter did not finish within 120 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let all = String::from_utf8(reading.join().unwrap()).unwrap();
    assert!(status.success(), "the starter failed: {status}");
    let mut counts = std::collections::BTreeMap::new();
    for line in all.lines().filter(|l| l.starts_with('[')) {
        let (tag, body) = line
            .split_once("] ")
            .unwrap_or_else(|| panic!("no tag: {:.80}", line));
        let name = &tag[1..];
        let letter = if name == "starter" {
            's'
        } else {
            name.chars().next().unwrap()
        };
        assert!(
            body.len() == LINE_LEN && body.chars().all(|c| c == letter),
            "[{name}]'s line is spliced: {} bytes, starting {:.60}",
            body.len(),
            body
        );
        *counts.entry(name.to_owned()).or_insert(0) += 1;
    }
    for name in ["a", "b", "c", "starter"] {
        assert_eq!(counts.get(name), Some(&LINES), "{name}: {counts:?}");
    }
}
