//! The parent-death signal: a child started with [`Spec::parent_death_signal`] gets it when
//! its starter dies, and one started without it gets nothing. The starter is this test
//! binary started again; this process is the children's subreaper, so it reaps them and sees
//! how they ended. (Its own file: being a subreaper must not touch other tests.)
#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

use std::io::Read;
use std::time::{Duration, Instant};

use onav_proc::{Output, Process, Spec};

const WAIT: Duration = Duration::from_secs(20);
/// Set when this test binary runs as the starter.
const STARTER_ENV: &str = "ONAV_PROC_TEST_STARTER";

/// Not a test of its own: the starter (a no-op when run normally). Starts `sleep` with the
/// signal asked for, prints its pid, and waits to be killed.
#[test]
fn starter() {
    let Ok(mode) = std::env::var(STARTER_ENV) else {
        return;
    };
    let signal = (mode == "term").then_some(libc::SIGTERM);
    let p = Process::spawn(
        &Spec::new("sleeper", "/bin/sleep")
            .arg("60")
            .parent_death_signal(signal),
    )
    .unwrap();
    println!("child {}", p.id());
    println!("READY");
    // Never drop `p` (that would kill it): wait here until this process is killed.
    std::mem::forget(p);
    let _ = std::io::stdin().read_to_end(&mut Vec::new());
}

/// Starts the starter in `mode`, kills it (SIGKILL, reaped), and returns its orphaned child,
/// now this subreaper's.
fn orphan(mode: &str) -> libc::pid_t {
    let exe = std::env::current_exe().unwrap();
    let spec = Spec::new("starter", exe)
        .args(["starter", "--exact", "--nocapture", "--test-threads=1"])
        .env(STARTER_ENV, mode)
        .stdin_piped()
        .stdout(Output::keep());
    let mut starter = Process::spawn(&spec).unwrap();
    starter.wait_ready(WAIT).unwrap();
    let line = starter
        .stdout()
        .wait_for(0, WAIT, |l| l.contains("child "))
        .unwrap()
        .1;
    // (libtest may have written `test starter ... ` before it on the same line.)
    let child = line
        .rsplit("child ")
        .next()
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    // Reaped when this returns: the kernel sends the parent-death signal while the starter
    // exits, before it can be reaped.
    starter.kill().unwrap();
    child
}

/// Reaps `child` without waiting: its wait status, if it has ended.
fn reap_now(child: libc::pid_t) -> Option<libc::c_int> {
    let mut status = 0;
    // SAFETY: waitpid(2) on a child of ours (reparented to this subreaper), with a valid
    // pointer to an int for the status.
    let rc = unsafe { libc::waitpid(child, &mut status, libc::WNOHANG) };
    (rc == child).then_some(status)
}

/// Whether `signal` is pending for `pid` (its /proc status masks).
fn pending(pid: libc::pid_t, signal: libc::c_int) -> bool {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let bit = 1u64 << (signal - 1);
    status
        .lines()
        .filter_map(|l| {
            l.strip_prefix("SigPnd:")
                .or_else(|| l.strip_prefix("ShdPnd:"))
        })
        .any(|mask| u64::from_str_radix(mask.trim(), 16).unwrap() & bit != 0)
}

#[test]
fn a_child_gets_the_parent_death_signal_when_its_starter_dies_and_not_without_it() {
    // SAFETY: prctl(PR_SET_CHILD_SUBREAPER, 1) takes integers only.
    assert_eq!(
        unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1 as libc::c_ulong, 0, 0, 0) },
        0
    );

    // Asked for: the orphan gets SIGTERM and ends by it.
    let child = orphan("term");
    let end = Instant::now() + WAIT;
    let status = loop {
        if let Some(status) = reap_now(child) {
            break status;
        }
        assert!(Instant::now() < end, "the orphan did not end");
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(libc::WIFSIGNALED(status), "{status:#x}");
    assert_eq!(libc::WTERMSIG(status), libc::SIGTERM);

    // Off (the default): the starter is gone and no signal came to its child.
    let child = orphan("off");
    assert_eq!(reap_now(child), None, "the orphan still runs");
    assert!(!pending(child, libc::SIGTERM) && !pending(child, libc::SIGKILL));
    // SAFETY: kill(2) and waitpid(2) on our own (reparented) child; no memory but the status.
    unsafe {
        libc::kill(child, libc::SIGKILL);
        libc::waitpid(child, std::ptr::null_mut(), 0);
    }
}
