//! The process helper on real children (`/bin/sh` scripts, and this test binary started again
//! as a forwarding parent): READY, its failures, kept and forwarded lines, the ordered stop,
//! the process group.
#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

use std::io::Write;
use std::os::unix::process::ExitStatusExt;
use std::time::Duration;

use onav_proc::{Forward, Output, Process, ReadyError, Spec};

/// The longest any wait of these tests lasts (a bound, never a pace).
const WAIT: Duration = Duration::from_secs(20);

fn sh(name: &str, script: &str) -> Spec {
    Spec::new(name, "/bin/sh").args(["-c", script])
}

#[test]
fn ready_is_seen_after_the_lines_before_it_and_the_lines_are_kept_in_order() {
    let spec = sh(
        "p",
        "echo 'rt: ok'; printf ' READY \\n'; echo after; cat >/dev/null",
    )
    .stdin_piped()
    .stdout(Output::keep());
    let mut p = Process::spawn(&spec).unwrap();
    p.wait_ready(WAIT).unwrap();
    assert_eq!(
        p.wait_stdout_line(WAIT, |l| l == "after").as_deref(),
        Some("after")
    );
    assert_eq!(p.stdout().all(), ["rt: ok", " READY ", "after"]);
    p.close_stdin();
    let status = p.wait_exit(WAIT).unwrap();
    assert!(status.success(), "{status}");
    assert!(p.stdout().is_closed());
}

#[test]
fn a_process_that_exits_before_ready_is_reported_with_its_status() {
    let spec = sh("early", "echo 'bad config: rate_hz' >&2; exit 3")
        .stdout(Output::keep())
        .stderr(Output::keep());
    let mut p = Process::spawn(&spec).unwrap();
    match p.wait_ready(WAIT) {
        Err(ReadyError::Exited { status, name, .. }) => {
            assert_eq!(status.code(), Some(3));
            assert_eq!(name, "early");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(p.stderr().all(), ["bad config: rate_hz"]);
    let text = p.wait_ready(WAIT).unwrap_err().to_string();
    assert!(text.starts_with("early: not ready after "), "{text}");
    assert!(text.contains("exited: exit status: 3"), "{text}");
}

#[test]
fn a_silent_process_is_not_ready_when_the_bound_passes_and_drop_kills_it() {
    let spec = sh("silent", "exec sleep 60").stdout(Output::keep());
    let mut p = Process::spawn(&spec).unwrap();
    // The bound itself is what is tested: it must pass, and the child still run.
    let bound = Duration::from_millis(300);
    match p.wait_ready(bound) {
        Err(ReadyError::TimedOut { waited, .. }) => assert!(waited >= bound, "{waited:?}"),
        other => panic!("{other:?}"),
    }
    assert!(p.is_running());
    let pid = p.id() as libc::pid_t;
    drop(p);
    // Dropped: killed and reaped, so the pid is gone (not even a zombie of ours).
    // SAFETY: kill(2) with signal 0 only checks the pid; no memory is involved.
    let rc = unsafe { libc::kill(pid, 0) };
    assert_eq!(rc, -1);
    assert_eq!(
        std::io::Error::last_os_error().raw_os_error(),
        Some(libc::ESRCH)
    );
}

#[test]
fn ready_needs_a_stdout_read_line_by_line() {
    let mut p = Process::spawn(&sh("blind", "echo READY").stdout(Output::Null)).unwrap();
    assert!(matches!(
        p.wait_ready(WAIT),
        Err(ReadyError::NotWatched { .. })
    ));
}

#[test]
fn bytes_that_are_not_utf8_are_kept_lossily_and_the_pipe_is_drained_to_its_end() {
    // 2 MiB after a bad byte: more than a pipe holds, so the child blocks unless we drain.
    let script = "printf 'a\\377b\\n'; head -c 2048000 /dev/zero | tr '\\0' 'x' | fold -w 1000; echo; echo READY";
    let mut p = Process::spawn(&sh("bytes", script).stdout(Output::keep())).unwrap();
    p.wait_ready(WAIT).unwrap();
    let lines = p.stdout().all();
    assert_eq!(lines[0], "a\u{FFFD}b");
    assert!(lines[1..lines.len() - 1].iter().all(|l| l.len() == 1000));
    assert!(p.wait_exit(WAIT).unwrap().success());
}

#[test]
fn stop_sends_sigint_and_returns_the_exit_status() {
    let spec = sh(
        "polite",
        "trap 'echo stopping; exit 7' INT; echo READY; while :; do sleep 0.05; done",
    )
    .stdout(Output::keep());
    let mut p = Process::spawn(&spec).unwrap();
    p.wait_ready(WAIT).unwrap();
    let stopped = p.stop(WAIT).unwrap();
    assert!(!stopped.killed);
    assert_eq!(stopped.status.code(), Some(7));
    // The exit's output is all there when stop returns.
    assert_eq!(p.stdout().all(), ["READY", "stopping"]);
    // Stopping again just says how it ended.
    assert_eq!(p.stop(WAIT).unwrap(), stopped);
}

#[test]
fn a_process_that_ignores_sigint_is_killed_after_the_grace_period() {
    let spec = sh("stubborn", "trap '' INT; echo READY; exec sleep 60").stdout(Output::keep());
    let mut p = Process::spawn(&spec).unwrap();
    p.wait_ready(WAIT).unwrap();
    let stopped = p.stop(Duration::from_millis(300)).unwrap();
    assert!(stopped.killed);
    assert_eq!(stopped.status.signal(), Some(libc::SIGKILL));
}

#[test]
fn a_child_runs_in_the_starters_process_group_unless_asked_for_its_own() {
    // SAFETY: getpgid(2) on ourselves (0) or on our own, not yet reaped child: no memory.
    let ours = unsafe { libc::getpgid(0) };
    let script = "echo READY; exec sleep 60";
    for own in [false, true] {
        let spec = sh("group", script)
            .stdout(Output::keep())
            .own_process_group(own);
        let mut p = Process::spawn(&spec).unwrap();
        p.wait_ready(WAIT).unwrap();
        let pid = p.id() as libc::pid_t;
        // SAFETY: as above.
        let group = unsafe { libc::getpgid(pid) };
        if own {
            assert_eq!(group, pid, "a group of its own");
        } else {
            assert_eq!(group, ours, "the starter's group");
        }
        assert!(p.stop(WAIT).is_ok());
    }
}

#[test]
fn spawning_what_does_not_exist_names_the_process_and_the_program() {
    let err = Process::spawn(&Spec::new("ghost", "/nonexistent/onav-ghost")).unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with("ghost: cannot start /nonexistent/onav-ghost: "),
        "{text}"
    );
    match err {
        onav_proc::SpawnError::Start { source, .. } => {
            assert_eq!(source.kind(), std::io::ErrorKind::NotFound)
        }
        other => panic!("{other:?}"),
    }
}

/// Set when this test binary runs as the forwarding parent of
/// [`forwarded_lines_of_two_children_are_never_spliced`].
const FORWARDER_ENV: &str = "ONAV_PROC_TEST_FORWARDER";
/// Lines each child writes.
const LINES: usize = 2000;

/// Not a test of its own: the forwarding parent (a no-op when run normally). Two children write
/// long lines as fast as they can; both are forwarded to this process's stdout.
#[test]
fn forwarding_parent() {
    if std::env::var_os(FORWARDER_ENV).is_none() {
        return;
    }
    let line = |c: char| {
        format!(
            "i=0; while [ $i -lt {LINES} ]; do echo {}; i=$((i+1)); done; echo READY",
            c.to_string().repeat(3000)
        )
    };
    let mut children: Vec<Process> = ['a', 'b']
        .into_iter()
        .map(|c| {
            let spec = sh(&c.to_string(), &line(c)).stdout(Output::forward(Forward::Stdout));
            Process::spawn(&spec).unwrap()
        })
        .collect();
    for p in &mut children {
        p.wait_ready(WAIT).unwrap();
        assert!(p.wait_exit(WAIT).unwrap().success());
    }
    std::io::stdout().flush().unwrap();
}

#[test]
fn forwarded_lines_of_two_children_are_never_spliced() {
    let exe = std::env::current_exe().unwrap();
    let spec = Spec::new("forwarder", exe)
        .args([
            "forwarding_parent",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(FORWARDER_ENV, "1")
        .stdout(Output::keep());
    let mut p = Process::spawn(&spec).unwrap();
    let status = p.wait_exit(Duration::from_secs(120)).unwrap();
    assert!(status.success(), "{status}\n{}", p.stdout().text());
    let lines = p.stdout().all();
    let mut counts = [0usize; 2];
    for l in &lines {
        // libtest writes `test forwarding_parent ... ` with no newline before the test runs.
        let l = l.strip_prefix("test forwarding_parent ... ").unwrap_or(l);
        for (i, c) in ['a', 'b'].into_iter().enumerate() {
            if let Some(body) = l.strip_prefix(&format!("[{c}] ")) {
                assert!(
                    body == "READY" || body == c.to_string().repeat(3000),
                    "a spliced or broken line: {}...",
                    &l[..l.len().min(80)]
                );
                counts[i] += 1;
            }
        }
    }
    assert_eq!(counts, [LINES + 1, LINES + 1], "every line forwarded once");
}
